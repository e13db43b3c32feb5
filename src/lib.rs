//! The causarm experiments, end to end: each is a sequence of resumable stages writing into a run
//! directory `runs/<experiment>/<preset>-seed<seed>/` (`config.toml`, `data/`, and, as the later
//! stages land, `models/`, `figures/`, `metrics.json`, `report.md`).
//!
//! The binary (`src/main.rs`, run through `cargo xtask experiment-N`) parses the command line into
//! an [`ExperimentPlan`] and calls [`run`].

pub mod experiment1;
pub mod report;
pub mod shap;

use anyhow::{Context, Result, bail};
use causarm_datagen::{MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig, Summary, generate};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Makes a progress callback for a task of that name and size: the callback takes the number done.
pub type Progress<'a> = &'a dyn Fn(&str, u64) -> Box<dyn Fn(u64) + Sync>;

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
}

/// The stages of an experiment, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Stage {
    /// Every stage built so far.
    All,
    /// Data generation only.
    Datagen,
    /// The models and the report (data generation first if it is not done).
    Models,
}

/// The routine of a run, with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RoutineConfig {
    /// Experiment 1.
    MotorBabbling(MotorBabbling),
    /// Experiment 2.
    MagnetPlay(MagnetPlay),
    /// Experiment 3.
    PickAndPlace(PickAndPlace),
}

impl RoutineConfig {
    fn routine(&self) -> &dyn Routine {
        match self {
            RoutineConfig::MotorBabbling(r) => r,
            RoutineConfig::MagnetPlay(r) => r,
            RoutineConfig::PickAndPlace(r) => r,
        }
    }
}

/// The full config of a run, saved as `config.toml` in its directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// 1, 2 or 3.
    pub experiment: u8,
    /// The preset it was made from.
    pub preset: Preset,
    /// The run seed.
    pub seed: u64,
    /// Data generation.
    pub datagen: RunConfig,
    /// The routine.
    pub routine: RoutineConfig,
    /// Experiment 1's models (the other experiments' models are not built yet).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub models: Option<experiment1::Exp1Models>,
}

impl ExperimentConfig {
    /// The config of experiment `n` at `preset` with `seed`.
    pub fn new(n: u8, preset: Preset, seed: u64) -> Result<Self> {
        let (episodes, per_shard, routine) = match (n, preset) {
            (1, p) => {
                let (episodes, steps) = match p {
                    Preset::Smoke => (5, 100),
                    Preset::Quick => (50, 1000),
                    Preset::Thesis => (500, 1000),
                };
                (
                    episodes,
                    10,
                    RoutineConfig::MotorBabbling(MotorBabbling { steps_per_episode: steps, ..Default::default() }),
                )
            }
            (2, p) => {
                let (episodes, steps) = match p {
                    Preset::Smoke => (2, 100),
                    Preset::Quick => (40, 500),
                    Preset::Thesis => (4000, 500),
                };
                (episodes, 20, RoutineConfig::MagnetPlay(MagnetPlay { steps_per_episode: steps, ..Default::default() }))
            }
            (3, p) => {
                let episodes = match p {
                    Preset::Smoke => 4,
                    Preset::Quick => 1000,
                    Preset::Thesis => 12_000,
                };
                (episodes, 500, RoutineConfig::PickAndPlace(PickAndPlace::default()))
            }
            (other, _) => bail!("there is no experiment {other}; the thesis has experiments 1, 2 and 3"),
        };
        Ok(ExperimentConfig {
            experiment: n,
            preset,
            seed,
            datagen: RunConfig { episodes, episodes_per_shard: per_shard.min(episodes), seed },
            routine,
            models: (n == 1).then(|| experiment1::Exp1Models::for_preset(preset)),
        })
    }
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
    /// The plan for experiment `n` under `out`.
    pub fn new(n: u8, preset: Preset, seed: u64, stage: Stage, out: &Path) -> Result<Self> {
        let config = ExperimentConfig::new(n, preset, seed)?;
        let dir = out.join(format!("experiment-{n}")).join(format!("{}-seed{seed}", preset.name()));
        Ok(ExperimentPlan { config, stage, dir })
    }

    /// The plan of a config file for experiment `n` (a `config.toml` of an earlier run, or one
    /// printed by `--print-config` and edited), run in `out/experiment-N/<file stem>/`.
    pub fn from_config_file(n: u8, file: &Path, stage: Stage, out: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        let config: ExperimentConfig =
            toml::from_str(&text).with_context(|| format!("{} is not a valid experiment config", file.display()))?;
        config.validate(n).with_context(|| format!("in {}", file.display()))?;
        let stem = file.file_stem().and_then(|s| s.to_str()).filter(|s| !s.is_empty() && *s != "config");
        let name = stem.map(str::to_owned).unwrap_or_else(|| format!("custom-seed{}", config.seed));
        let dir = out.join(format!("experiment-{n}")).join(name);
        Ok(ExperimentPlan { config, stage, dir })
    }
}

impl ExperimentConfig {
    /// Checks that the config is experiment `n`'s and that its numbers make sense.
    pub fn validate(&self, n: u8) -> Result<()> {
        if self.experiment != n {
            bail!("the config is experiment {}'s, not experiment {n}'s", self.experiment);
        }
        let routine_ok = matches!(
            (n, &self.routine),
            (1, RoutineConfig::MotorBabbling(_))
                | (2, RoutineConfig::MagnetPlay(_))
                | (3, RoutineConfig::PickAndPlace(_))
        );
        if !routine_ok {
            bail!("experiment {n} does not use the routine of this config");
        }
        if self.datagen.episodes == 0 || self.datagen.episodes_per_shard == 0 {
            bail!("datagen.episodes and datagen.episodes_per_shard must be at least 1");
        }
        if let Some(m) = &self.models {
            if n != 1 {
                bail!("`models` is only built for experiment 1 so far");
            }
            m.validate()?;
        }
        Ok(())
    }
}

/// Runs the plan's stages; a stage whose output exists for the same config is not redone.
pub fn run(plan: &ExperimentPlan, progress: Progress) -> Result<Summary> {
    std::fs::create_dir_all(&plan.dir).with_context(|| format!("cannot create {}", plan.dir.display()))?;
    let config_path = plan.dir.join("config.toml");
    let text = toml::to_string_pretty(&plan.config).context("config serialises")?;
    if config_path.exists() {
        let old =
            std::fs::read_to_string(&config_path).with_context(|| format!("cannot read {}", config_path.display()))?;
        if old != text {
            bail!(
                "{} holds another config than this run's (an older version or edited by hand); remove the directory or pass another --out",
                config_path.display()
            );
        }
    } else {
        let tmp = config_path.with_extension("toml.tmp");
        std::fs::write(&tmp, &text).with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &config_path)?;
    }
    let routine = plan.config.routine.routine();
    let bar = progress("datagen", plan.config.datagen.episodes);
    let summary = generate(routine, &plan.dir.join("data"), &plan.config.datagen, &*bar)
        .with_context(|| format!("data generation into {}", plan.dir.join("data").display()))?;
    if plan.stage != Stage::Datagen {
        if let Some(models) = &plan.config.models {
            experiment1::run_models(&plan.dir, &plan.config, models, progress)?;
        } else {
            tracing::warn!("experiment {}: only data generation is built so far", plan.config.experiment);
        }
    }
    Ok(summary)
}
