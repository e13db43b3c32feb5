//! The causarm experiments, end to end: each is a sequence of resumable stages writing into a run
//! directory `runs/<experiment>/<preset>-seed<seed>/` (`config.toml`, `data/`, `models/`,
//! `figures/`, `metrics.json`, `report.md`).
//!
//! The binary (`src/main.rs`, run through `cargo xtask experiment-N`) parses the command line into
//! an [`ExperimentPlan`] and calls [`run`].
//!
//! # Module map
//! * [`config`]: [`ExperimentConfig`], one variant per experiment, each a [`config::Config`] of the
//!   common settings, its routine and its models; validated with the field's name.
//! * [`pipeline`]: what every experiment's stages share: [`pipeline::RunDir`], cached stage
//!   results that are refused (never silently redone) when unusable, progress [`pipeline::Task`]s.
//! * [`report`]: rows beside the thesis's figures, `metrics.json`, markdown built from data.
//! * [`thesis`]: the thesis's own figures, read once from the bundled reference file.
//! * [`experiment1`]: experiment 1's models config, stages, report and analysis; [`experiment2`]
//!   and [`experiment3`] the same for experiments 2 and 3.
//! * [`shap`]: the exported FM explained by DeepSHAP and KernelSHAP (its linear part exactly).
//! * [`intervention`]: recorded states restored in the simulator, intervened on, re-simulated.
//! * [`render`]: clips of recorded episodes (GIF and contact sheet; drawing with the `render`
//!   feature), linked by the reports.

pub mod config;
pub mod experiment1;
pub mod experiment2;
pub mod experiment3;
pub mod goal;
pub mod intervention;
pub mod jobs;
pub mod pipeline;
pub mod render;
pub mod report;
pub mod shap;
pub mod thesis;

pub use config::{Experiment, ExperimentConfig};
pub use pipeline::{Progress, RunDir, Task, no_progress};

use anyhow::{Context, Result, bail};
use causarm_datagen::{Summary, generate, generate_shard, merge_shards, shard_count};
use jobs::{Graph, Job, Scope};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How big a run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Seconds: for tests.
    Smoke,
    /// Minutes on a 2-core laptop (the default).
    Quick,
    /// The thesis's scale.
    Thesis,
}

impl Preset {
    /// The preset's name in paths.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Smoke => "smoke",
            Preset::Quick => "quick",
            Preset::Thesis => "thesis",
        }
    }

    /// The value of this preset among one per preset (a size, an epoch count).
    pub fn pick<T>(self, smoke: T, quick: T, thesis: T) -> T {
        match self {
            Preset::Smoke => smoke,
            Preset::Quick => quick,
            Preset::Thesis => thesis,
        }
    }
}

/// Where a run stops. Every stage saves its result and reuses it when run again, so
/// [`Stage::All`] also continues a run stopped after [`Stage::Datagen`] (or interrupted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Stage {
    /// Data generation (if not done), the models (each reused if saved), and the report.
    All,
    /// Data generation only.
    Datagen,
}

/// A validated plan: what to run and where.
#[derive(Debug, Clone)]
pub struct ExperimentPlan {
    /// The config.
    pub config: ExperimentConfig,
    /// Which stages.
    pub stage: Stage,
    /// The run directory.
    pub dir: PathBuf,
}

impl ExperimentPlan {
    /// The plan for `experiment` under `out`.
    pub fn new(experiment: Experiment, preset: Preset, seed: u64, stage: Stage, out: &Path) -> Result<Self> {
        let config = ExperimentConfig::new(experiment, preset, seed)?;
        let dir = out.join(experiment.to_string()).join(format!("{}-seed{seed}", preset.name()));
        Ok(ExperimentPlan { config, stage, dir })
    }

    /// The plan of a config file for `experiment` (a `config.toml` of an earlier run, or one
    /// printed by `--print-config` and edited), run in `out/experiment-N/<file stem>/`.
    pub fn from_config_file(experiment: Experiment, file: &Path, stage: Stage, out: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        let config =
            ExperimentConfig::from_toml(experiment, &text).with_context(|| format!("in {}", file.display()))?;
        let stem = file.file_stem().and_then(|s| s.to_str()).filter(|s| !s.is_empty() && *s != "config");
        let name = stem.map(str::to_owned).unwrap_or_else(|| format!("custom-seed{}", config.seed()));
        let dir = out.join(experiment.to_string()).join(name);
        Ok(ExperimentPlan { config, stage, dir })
    }
}

/// What a run did: its data generation's summary and the headline figures of its report (none
/// when it stopped after the data).
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// Data generation's summary (`data/summary.json`).
    pub data: Summary,
    /// A few lines of the report's figures, for the run's closing lines.
    pub headline: Vec<report::Headline>,
}

/// Runs the plan's stages; a stage whose output exists for the same config is not redone.
pub fn run(plan: &ExperimentPlan, progress: Progress) -> Result<RunOutcome> {
    let dir = prepare(plan)?;
    let datagen = plan.config.datagen();
    let bar = progress(&Task::new("datagen", datagen.episodes, "episodes"));
    let summary = generate(plan.config.routine(), &dir.data(), datagen, &*bar)
        .with_context(|| format!("data generation into {}", dir.data().display()))?;
    if plan.stage == Stage::Datagen {
        return Ok(RunOutcome { data: summary, headline: Vec::new() });
    }
    // A clip of episode 0 for the report (with the `render` feature; a failure only warns).
    render::experiment_clip(&dir, &plan.config);
    let headline = run_models(&dir, &plan.config, progress, &Scope::all())?;
    Ok(RunOutcome { data: summary, headline })
}

/// Creates the run directory and writes its `config.toml`, or checks the one there.
fn prepare(plan: &ExperimentPlan) -> Result<RunDir> {
    let dir = RunDir::new(&plan.dir);
    std::fs::create_dir_all(dir.root()).with_context(|| format!("cannot create {}", dir.root().display()))?;
    let config_path = dir.join("config.toml");
    let text = plan.config.to_toml();
    match std::fs::read_to_string(&config_path) {
        Ok(old) if old != text => bail!(
            "{} holds another config than this run's (an older version or edited by hand); remove the directory or \
             pass another --out",
            config_path.display()
        ),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => pipeline::write_atomic(&config_path, &text)?,
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", config_path.display())),
    }
    Ok(dir)
}

/// The model stages and the report of the run's experiment, computing what `scope` says.
fn run_models(
    dir: &RunDir,
    config: &ExperimentConfig,
    progress: Progress,
    scope: &Scope,
) -> Result<Vec<report::Headline>> {
    match config {
        ExperimentConfig::One(c) => experiment1::run_models(dir, c, progress, scope),
        ExperimentConfig::Two(c) => experiment2::run_models(dir, c, progress, scope),
        ExperimentConfig::Three(c) => experiment3::run_models(dir, c, progress, scope),
    }
}

/// The run's jobs ([`jobs`]): data generation's shards and their merge, the experiment's model
/// jobs in the order its stages walk them, the report last.
pub fn graph(config: &ExperimentConfig) -> Result<Graph> {
    let mut g = Graph::new(config.experiment());
    let run = config.datagen();
    let per_episode = jobs::Cost::REFERENCE.sim(config.routine().max_steps() as u64);
    let shards = (0..shard_count(run)?)
        .map(|i| {
            let episodes = (run.episodes - i * run.episodes_per_shard).min(run.episodes_per_shard);
            let files =
                [format!("data/{}", causarm_dataset::shard_file_name(i)), format!("data/stats/shard-{i:05}.json")];
            // A shard's episodes run side by side, on two threads (one node of the reference kind).
            Job::new(jobs::shard_job(i), &files, episodes as f64 * per_episode).threads(2)
        })
        .collect();
    g.layer("datagen", shards);
    g.layer(
        "datagen",
        vec![Job::new(jobs::DATA_MERGE, &["data/manifest.json".into(), "data/summary.json".into()], 0.1)],
    );
    match config {
        ExperimentConfig::One(c) => experiment1::graph(&mut g, c),
        ExperimentConfig::Two(c) => experiment2::graph(&mut g, c),
        ExperimentConfig::Three(c) => experiment3::graph(&mut g, c),
    }
    // The report draws the figures, then writes its text; experiment 2 also its relations.
    let mut report = vec!["figures/".to_owned()];
    if config.experiment() == Experiment::Two {
        report.push("relations.json".into());
    }
    report.extend(["report.md".into(), "metrics.json".into()]);
    g.last("report", vec![Job::new(jobs::REPORT, &report, 5.0)]);
    g.validate()?;
    Ok(g)
}

/// Writes the plan's run directory for a scheduler: `config.toml` (checked against one there) and
/// `jobs.json` ([`graph`]); returns the graph.
pub fn write_graph(plan: &ExperimentPlan) -> Result<Graph> {
    let dir = prepare(plan)?;
    let g = graph(&plan.config)?;
    pipeline::save_json(&dir.join("jobs.json"), g)
}

/// Runs the one job `id` of the run in `dir` (`causarm job DIR ID`): idempotent (a job done before
/// is left as it is), atomic (every file it writes is written whole, the job's record last), and
/// refused with the missing job's name when a job it waits for has not run.
pub fn run_job(dir: &Path, id: &str, progress: Progress) -> Result<JobRun> {
    let config_path = dir.join("config.toml");
    if !config_path.exists() {
        bail!(
            "there is no {}: is {} a run directory (`causarm jobs` makes one)?",
            config_path.display(),
            dir.display()
        );
    }
    let config = ExperimentConfig::read(&config_path)?;
    let g = graph(&config)?;
    let job = g.job(id)?;
    if job.writes.iter().all(|f| dir.join(f).exists()) {
        return Ok(JobRun::AlreadyDone);
    }
    for before in &job.after {
        let spec = g.job(before)?;
        if let Some(file) = spec.writes.iter().find(|f| !dir.join(f).exists()) {
            bail!(
                "job {id} needs {file}, which job {before} writes and has not written yet: run `causarm job {} {before}` first",
                dir.display()
            );
        }
    }
    if id == jobs::REPORT {
        // On this thread, as a local run draws it: the renderer's GL context stays on it.
        render::experiment_clip(&RunDir::new(dir), &config);
    }
    // The job's work on as many threads as its spec reserves (the bytes do not depend on it).
    let threads = job.threads;
    causarm_models::with_threads(threads, || job_work(dir, id, &config, progress))
}

/// The work of [`run_job`], once its inputs are checked.
fn job_work(dir: &Path, id: &str, config: &ExperimentConfig, progress: Progress) -> Result<JobRun> {
    let run = RunDir::new(dir);
    let datagen = config.datagen();
    if let Some(shard) = id.strip_prefix("data/shard-") {
        let shard: u64 = shard.parse().with_context(|| format!("`{id}` names no shard"))?;
        let bar = progress(&Task::new(id, datagen.episodes_per_shard, "episodes"));
        generate_shard(config.routine(), &run.data(), datagen, shard, &*bar)?;
        return Ok(JobRun::Ran);
    }
    if id == jobs::DATA_MERGE {
        merge_shards(config.routine(), &run.data(), datagen)?;
        return Ok(JobRun::Ran);
    }
    let needs = graph(config)?.needs(id);
    match run_models(&run, config, progress, &Scope::only(id, needs)) {
        Err(e) if jobs::is_done(&e) => Ok(JobRun::Ran),
        Err(e) => Err(e.context(format!("job {id} of {}", dir.display()))),
        Ok(_) => Ok(JobRun::Ran),
    }
}

/// What [`run_job`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobRun {
    /// It ran the job.
    Ran,
    /// Every file the job writes was there: nothing was done.
    AlreadyDone,
}
