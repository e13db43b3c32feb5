//! Clips of recorded episodes: an episode of a run's dataset replayed from its seed and drawn
//! from a named camera into an animated GIF and a PNG contact sheet in the run's `figures/`.
//!
//! The drawing needs the `render` feature (causarm-sim's offscreen renderer, an EGL driver at run
//! time); `cargo xtask render RUN` and `cargo xtask experiment-N` build with it. What the reports
//! need ([`ClipInfo`], [`clips`], [`add_clips`]) is always built, so a report links the clips a
//! run has whichever binary writes it.
//!
//! A clip is checked against the data: every state the replay passes through is compared, bit
//! for bit, with the row the dataset recorded, so a clip never shows another episode than the one
//! recorded (after a change of the simulator or the routine, the replay is refused).

use crate::pipeline::{RunDir, load_json};
use crate::report::Markdown;
use anyhow::Result;
use serde::{Deserialize, Serialize};

/// What to draw of which episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipSpec {
    /// The episode's index in the run (its id in the dataset).
    pub episode: u64,
    /// The camera: `front`, `side` or `top`.
    pub camera: String,
    /// Frame width (px).
    pub width: u32,
    /// Frame height (px).
    pub height: u32,
    /// The first step drawn; `None`: one second before the magnet first switches on (the
    /// approach to the first pick), or the episode's start for a robot without a magnet.
    pub start_step: Option<usize>,
    /// How much of the episode to draw (simulated s).
    pub seconds: f64,
    /// One frame every `every` environment steps.
    pub every: usize,
    /// Frames on the contact sheet, spread evenly over the clip.
    pub sheet_frames: usize,
}

impl Default for ClipSpec {
    /// Episode 0 from the front, 480 x 360, 10 s from the automatic start, every 2nd step (12
    /// frames a second at the thesis's 1/24 s steps), 12 frames on the sheet.
    fn default() -> Self {
        ClipSpec {
            episode: 0,
            camera: "front".into(),
            width: 480,
            height: 360,
            start_step: None,
            seconds: 10.0,
            every: 2,
            sheet_frames: 12,
        }
    }
}

impl ClipSpec {
    /// The file stem of its figures: `clip-episode<E>-<camera>`.
    pub fn stem(&self) -> String {
        format!("clip-episode{}-{}", self.episode, self.camera)
    }

    /// Checks the numbers a command line may get wrong; the error names the field.
    pub fn validate(&self) -> Result<()> {
        anyhow::ensure!(self.every >= 1, "`every` must be at least 1 step");
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= 600.0,
            "`seconds` must be in (0, 600], is {}",
            self.seconds
        );
        anyhow::ensure!((1..=64).contains(&self.sheet_frames), "`sheet_frames` must be in 1..=64");
        Ok(())
    }
}

/// A clip as written: its spec, what it shows and what it cost. Saved beside the figures as
/// `figures/<stem>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipInfo {
    /// What was asked.
    pub spec: ClipSpec,
    /// The routine that recorded the episode.
    pub routine: String,
    /// The first and the last step drawn.
    pub steps: [usize; 2],
    /// Recorded states in the episode.
    pub episode_rows: usize,
    /// Frames in the GIF.
    pub frames: usize,
    /// The GIF's delay between frames (1/100 s; GIF's unit).
    pub delay_cs: u16,
    /// Seconds spent drawing the frames (wall clock).
    pub render_s: f64,
    /// Frames drawn per second of `render_s`.
    pub frames_per_s: f64,
    /// Seconds for the whole clip: replay, drawing, encoding, writing.
    pub total_s: f64,
    /// The GIF, relative to the run directory.
    pub gif: String,
    /// The contact sheet, relative to the run directory.
    pub sheet: String,
}

/// The config a run directory holds (`config.toml`), whichever experiment it is of.
pub fn run_config(run: &RunDir) -> Result<crate::ExperimentConfig> {
    let path = run.join("config.toml");
    if !path.exists() {
        anyhow::bail!("there is no {} (is {} a run directory?)", path.display(), run.root().display());
    }
    crate::ExperimentConfig::read(&path)
}

/// The clips a run has (`figures/clip-*.json`), by file name.
pub fn clips(run: &RunDir) -> Result<Vec<ClipInfo>> {
    let dir = run.root().join("figures");
    let Ok(entries) = std::fs::read_dir(&dir) else { return Ok(Vec::new()) };
    let mut paths: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("clip-") && name.ends_with(".json")
        })
        .collect();
    paths.sort();
    let mut out = Vec::new();
    for p in paths {
        out.extend(load_json::<ClipInfo>(&p)?);
    }
    Ok(out)
}

/// The reports' section "The arm in motion": each clip of the run (GIF and contact sheet) with
/// what it shows, or a line saying how to render one.
pub fn add_clips(md: &mut Markdown, run: &RunDir) -> Result<()> {
    let clips = clips(run)?;
    md.section("The arm in motion");
    if clips.is_empty() {
        md.paragraph(&format!(
            "No clip yet: `cargo xtask render {}` replays episode 0 and draws it (it needs an EGL driver; \
             the error says which packages when it is missing).",
            run.root().display()
        ));
        return Ok(());
    }
    for c in &clips {
        md.paragraph(&format!(
            "Episode {} ({}), steps {}..={} of {} from the {} camera: {} frames, one every {} steps ({:.2} s), \
             replayed from its seed and checked state by state against the recorded data. The contact sheet \
             shows {} of them in reading order.",
            c.spec.episode,
            c.routine,
            c.steps[0],
            c.steps[1],
            c.episode_rows,
            c.spec.camera,
            c.frames,
            c.spec.every,
            f64::from(c.delay_cs) / 100.0,
            c.spec.sheet_frames.min(c.frames),
        ))
        .figure(&format!("episode {} ({} camera)", c.spec.episode, c.spec.camera), &c.gif)
        .figure(&format!("episode {} contact sheet", c.spec.episode), &c.sheet);
    }
    Ok(())
}

/// The clip an experiment run draws of itself (the default [`ClipSpec`]) before its report, when
/// it is missing and the binary has the `render` feature. A failure (no EGL driver, say) is a
/// warning, never the run's failure: the report then says how to render the clip.
pub fn experiment_clip(run: &RunDir, config: &crate::ExperimentConfig) {
    #[cfg(feature = "render")]
    {
        let spec = ClipSpec::default();
        let done = run.root().join("figures").join(format!("{}.json", spec.stem()));
        if done.exists() {
            return;
        }
        match drawing::render_clip(run, config, &spec) {
            Ok(info) => tracing::info!(frames = info.frames, seconds = info.total_s, "clip {}", info.gif),
            Err(e) => tracing::warn!("no clip for the report: {e:#}"),
        }
    }
    #[cfg(not(feature = "render"))]
    let _ = (run, config);
}

#[cfg(feature = "render")]
pub use drawing::{render_clip, write_clip};

#[cfg(feature = "render")]
mod drawing {
    use super::{ClipInfo, ClipSpec};
    use crate::ExperimentConfig;
    use crate::pipeline::{RunDir, write_atomic};
    use anyhow::{Context, Result, bail, ensure};
    use causarm_datagen::replay_episode;
    use causarm_dataset::Dataset;
    use causarm_layout::groups::MAGNET;
    use causarm_sim::Scene;
    use causarm_sim::render::{Camera, Frame, Renderer, clip};
    use std::time::Instant;

    /// Columns of the contact sheet.
    const SHEET_COLUMNS: u32 = 4;

    /// Replays episode `spec.episode` of the run in `run` (config `config`) from its seed, checks
    /// every state against the recorded one, draws the frames of `spec`'s window, and writes
    /// `figures/<stem>.gif`, `<stem>-sheet.png` and `<stem>.json`.
    pub fn render_clip(run: &RunDir, config: &ExperimentConfig, spec: &ClipSpec) -> Result<ClipInfo> {
        let started = Instant::now();
        spec.validate()?;
        let camera = Camera::from_name(&spec.camera)?;
        let routine = config.routine();
        let layout = routine.layout();
        let recorded = recorded_states(run, spec.episode)?;
        let dim = layout.state_dim();
        let rows = recorded.len() / dim;
        ensure!(rows >= 2, "episode {} has {rows} recorded state(s), too few to draw", spec.episode);

        let scene_config = routine.scene_config();
        let step_s = scene_config.step_duration_s();
        let start = match spec.start_step {
            Some(s) => s,
            None => auto_start(&layout, &recorded, step_s),
        };
        ensure!(start < rows - 1, "start step {start} is past the episode's last action (it has {rows} states)");
        let span = ((spec.seconds / step_s).round() as usize).max(1);
        let end = (start + span).min(rows - 2);

        let mut scene = Scene::new(scene_config).context("building the scene to replay in")?;
        let mut renderer = Renderer::new(&scene, spec.width, spec.height)?;
        let mut frames: Vec<Frame> = Vec::new();
        let mut render_s = 0.0;
        let mut failure: Option<anyhow::Error> = None;
        let mut visit = |t: usize, scene: &Scene, _: &causarm_datagen::Action| -> bool {
            let mut step = || -> Result<()> {
                let state = scene.observe().state(&layout)?;
                if state[..] != recorded[t * dim..(t + 1) * dim] {
                    bail!(
                        "the replay of episode {} departs from the recorded data at step {t}: the simulator, the \
                         routine or the config changed since the data were made",
                        spec.episode
                    );
                }
                if t >= start && (t - start).is_multiple_of(spec.every) {
                    let drawn = Instant::now();
                    frames.push(renderer.render(scene, camera)?);
                    render_s += drawn.elapsed().as_secs_f64();
                }
                Ok(())
            };
            if let Err(e) = step() {
                failure = Some(e);
                return false;
            }
            t < end
        };
        replay_episode(routine, &mut scene, spec.episode, config.datagen().seed, &mut visit)
            .with_context(|| format!("replaying episode {}", spec.episode))?;
        if let Some(e) = failure {
            return Err(e);
        }
        ensure!(!frames.is_empty(), "the replay ended before step {start}");

        let delay_cs = ((spec.every as f64 * step_s * 100.0).round() as u16).max(1);
        let stem = spec.stem();
        let (gif, sheet) = write_clip(run, &stem, &frames, delay_cs, spec.sheet_frames)?;
        let info = ClipInfo {
            spec: spec.clone(),
            routine: routine.name().to_owned(),
            steps: [start, start + spec.every * (frames.len() - 1)],
            episode_rows: rows,
            frames: frames.len(),
            delay_cs,
            render_s,
            frames_per_s: frames.len() as f64 / render_s.max(1e-9),
            total_s: 0.0,
            gif,
            sheet,
        };
        let info = ClipInfo { total_s: started.elapsed().as_secs_f64(), ..info };
        let json = serde_json::to_string_pretty(&info).context("serialising the clip's info")?;
        write_atomic(&run.figures()?.join(format!("{stem}.json")), json)?;
        Ok(info)
    }

    /// Writes `frames` as `figures/<stem>.gif` (each shown `delay_cs` / 100 s) and a contact
    /// sheet of `sheet_frames` of them, `figures/<stem>-sheet.png`, for any frames drawn from a
    /// scene (a replayed episode, an executed plan). Returns both paths relative to the run.
    pub fn write_clip(
        run: &RunDir,
        stem: &str,
        frames: &[Frame],
        delay_cs: u16,
        sheet_frames: usize,
    ) -> Result<(String, String)> {
        let picked: Vec<Frame> =
            clip::evenly_spaced(frames.len(), sheet_frames).into_iter().map(|i| frames[i].clone()).collect();
        let sheet = clip::contact_sheet(&picked, SHEET_COLUMNS, 4, [255; 3])?;
        let figures = run.figures()?;
        let (gif, png) = (format!("{stem}.gif"), format!("{stem}-sheet.png"));
        write_atomic(&figures.join(&gif), clip::gif(frames, delay_cs)?)?;
        write_atomic(&figures.join(&png), sheet.to_png()?)?;
        Ok((format!("figures/{gif}"), format!("figures/{png}")))
    }

    /// One second before the magnet first switches on, or the start.
    fn auto_start(layout: &causarm_layout::Layout, states: &[f64], step_s: f64) -> usize {
        let Some(magnet) = layout.state_range(MAGNET) else { return 0 };
        let dim = layout.state_dim();
        let first_on = states.chunks_exact(dim).position(|s| s[magnet.start] > 0.5);
        first_on.map_or(0, |t| t.saturating_sub((1.0 / step_s).round() as usize))
    }

    /// The recorded states of `episode`, `rows x state_dim`.
    fn recorded_states(run: &RunDir, episode: u64) -> Result<Vec<f64>> {
        let data =
            Dataset::open(run.data()).with_context(|| format!("opening the dataset of {}", run.root().display()))?;
        let Some(i) = data.shards().iter().position(|s| (s.episode_range[0]..s.episode_range[1]).contains(&episode))
        else {
            bail!(
                "episode {episode} is not in {} (it holds episodes 0..{} in {} complete shards)",
                data.dir().display(),
                data.shards().last().map_or(0, |s| s.episode_range[1]),
                data.shards().len()
            );
        };
        for e in data.shard_reader(i)?.episodes() {
            let e = e?;
            if e.id == episode {
                return Ok(e.states);
            }
        }
        bail!("episode {episode} was dropped by data generation (its simulation went unstable or its routine gave up)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run folder in a fresh temporary folder, removed when the `TempDir` is dropped.
    fn run_dir(name: &str) -> (tempfile::TempDir, RunDir) {
        let tmp = tempfile::Builder::new().prefix(&format!("causarm-render-{name}-")).tempdir().unwrap();
        let run = RunDir::new(tmp.path());
        (tmp, run)
    }

    fn info(episode: u64, camera: &str) -> ClipInfo {
        let spec = ClipSpec { episode, camera: camera.into(), ..ClipSpec::default() };
        let stem = spec.stem();
        ClipInfo {
            spec,
            routine: "magnet_play".into(),
            steps: [10, 250],
            episode_rows: 501,
            frames: 121,
            delay_cs: 8,
            render_s: 4.0,
            frames_per_s: 30.25,
            total_s: 5.0,
            gif: format!("figures/{stem}.gif"),
            sheet: format!("figures/{stem}-sheet.png"),
        }
    }

    /// A run without clips says how to make one; with clips, the section links each GIF and
    /// sheet, in file-name order.
    #[test]
    fn reports_link_the_clips_a_run_has() {
        let (_tmp, run) = run_dir("report");
        let mut md = Markdown::new("t");
        add_clips(&mut md, &run).unwrap();
        assert!(md.finish().contains("No clip yet: `cargo xtask render "), "{}", md.finish());

        let figures = run.figures().unwrap();
        for c in [info(3, "side"), info(0, "front")] {
            std::fs::write(figures.join(format!("{}.json", c.spec.stem())), serde_json::to_string(&c).unwrap())
                .unwrap();
        }
        std::fs::write(figures.join("mental_simulation.json"), "{}").unwrap();
        let found = clips(&run).unwrap();
        assert_eq!(found, vec![info(0, "front"), info(3, "side")]);
        let mut md = Markdown::new("t");
        add_clips(&mut md, &run).unwrap();
        let text = md.finish();
        let at = |s: &str| text.find(s).unwrap_or_else(|| panic!("no `{s}` in {text}"));
        assert!(at("(figures/clip-episode0-front.gif)") < at("(figures/clip-episode0-front-sheet.png)"));
        assert!(at("(figures/clip-episode0-front-sheet.png)") < at("(figures/clip-episode3-side.gif)"));
        assert!(text.contains("steps 10..=250 of 501 from the side camera: 121 frames, one every 2 steps (0.08 s)"));
    }

    /// A smoke run's episode replays to the recorded states and draws the window asked; a
    /// routine changed since the data were made is refused, and an episode not in the data is
    /// named.
    #[cfg(feature = "render")]
    #[test]
    fn a_clip_of_a_recorded_episode() {
        use crate::{ExperimentConfig, ExperimentPlan, Preset, Stage};
        let (_tmp, root) = run_dir("replay");
        let plan = ExperimentPlan::new(crate::Experiment::Two, Preset::Smoke, 0, Stage::Datagen, root.root()).unwrap();
        crate::run(&plan, &crate::no_progress).unwrap();
        let run = RunDir::new(&plan.dir);
        let config = run_config(&run).unwrap();
        assert_eq!(config, plan.config);
        let spec = ClipSpec { width: 96, height: 72, start_step: Some(10), seconds: 1.0, ..ClipSpec::default() };
        let info = render_clip(&run, &config, &spec).unwrap();
        // 1 s is 24 steps of 1/24 s: steps 10, 12, ..., 34.
        assert_eq!((info.steps, info.frames, info.delay_cs), ([10, 34], 13, 8));
        let gif = std::fs::read(run.join(&info.gif)).unwrap();
        assert!(gif.starts_with(b"GIF89a"), "not a GIF");
        let png = std::fs::read(run.join(&info.sheet)).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "not a PNG");
        assert_eq!(clips(&run).unwrap(), vec![info]);

        let mut changed = config.clone();
        let ExperimentConfig::Two(c) = &mut changed else { unreachable!("experiment 2's config") };
        c.routine.approach_speed_m *= 1.5;
        let err = format!("{:#}", render_clip(&run, &changed, &spec).unwrap_err());
        assert!(err.contains("departs from the recorded data at step"), "{err}");
        let far = ClipSpec { episode: 99, ..spec };
        let err = format!("{:#}", render_clip(&run, &config, &far).unwrap_err());
        assert!(err.contains("episode 99 is not in"), "{err}");
    }

    #[test]
    fn spec_refuses_impossible_numbers() {
        assert!(ClipSpec::default().validate().is_ok());
        let bad = |spec: ClipSpec, field: &str| {
            let err = spec.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        };
        bad(ClipSpec { every: 0, ..ClipSpec::default() }, "`every`");
        bad(ClipSpec { seconds: f64::NAN, ..ClipSpec::default() }, "`seconds`");
        bad(ClipSpec { sheet_frames: 0, ..ClipSpec::default() }, "`sheet_frames`");
    }
}
