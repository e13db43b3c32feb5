//! The config of a run: one type per experiment ([`ExperimentConfig`]), each a [`Config`] of the
//! settings every experiment has (preset, seed, data generation) plus its routine and its models.
//! A new experiment stage adds fields to its own models type; a new experiment adds a variant.
//!
//! The config travels as TOML (`config.toml` in every run directory, `--print-config`,
//! `--config FILE`); [`ExperimentConfig::from_toml`] refuses an unknown key, a wrong experiment or
//! an impossible value with the field's name.

pub mod common;
mod experiment;

use crate::Preset;
use crate::experiment1::Exp1Models;
use crate::experiment2::Exp2Models;
use crate::experiment3::Exp3Models;
use anyhow::{Context, Result, bail};
use causarm_datagen::{MagnetPlay, PickAndPlace, Routine, RunConfig};
use causarm_sim::SceneConfig;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use crate::experiment1::config::Exp1Config;
pub use crate::experiment2::config::Exp2Config;
pub use crate::experiment3::config::Exp3Config;
pub use common::{Config, ModelsConfig, ValidateRoutine, validate_fm_im};
pub use experiment::Experiment;

/// The full config of a run, saved as `config.toml` in its directory.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ExperimentConfig {
    /// Experiment 1.
    One(Exp1Config),
    /// Experiment 2.
    Two(Exp2Config),
    /// Experiment 3.
    Three(Exp3Config),
}

/// `each!(config, c => expr)`: `expr` on the inner [`Config`] of whichever experiment it is.
macro_rules! each {
    ($config:expr, $c:ident => $e:expr) => {
        match $config {
            ExperimentConfig::One($c) => $e,
            ExperimentConfig::Two($c) => $e,
            ExperimentConfig::Three($c) => $e,
        }
    };
}

impl ExperimentConfig {
    /// The config of `experiment` at `preset` with `seed`.
    pub fn new(experiment: Experiment, preset: Preset, seed: u64) -> Result<Self> {
        let run =
            |episodes: u64, per_shard: u64| RunConfig { episodes, episodes_per_shard: per_shard.min(episodes), seed };
        fn size<T>(preset: Preset, smoke: T, quick: T, thesis: T) -> T {
            match preset {
                Preset::Smoke => smoke,
                Preset::Quick => quick,
                Preset::Thesis => thesis,
            }
        }
        Ok(match experiment {
            Experiment::One => ExperimentConfig::One(Config {
                experiment,
                preset,
                seed,
                datagen: run(size(preset, 5, 50, 500), 10),
                routine: crate::experiment1::babbling_for_preset(preset),
                models: Exp1Models::for_preset(preset),
            }),
            Experiment::Two => ExperimentConfig::Two(Config {
                experiment,
                preset,
                seed,
                // Smoke: 30 whole episodes, so that the FM meets enough held cubes to beat
                // predicting no change on every head (at 10 x 100 steps it lost on both rotations).
                datagen: run(size(preset, 30, 200, 4000), 20),
                // The thesis never used joint 7 ("theta_6 = 0.0 throughout the experiment"): its
                // servo holds the start angle, so no command, and no intervention, can turn it.
                routine: MagnetPlay {
                    steps_per_episode: 500,
                    scene: SceneConfig { locked_joints: vec![6], ..SceneConfig::iiwa(1) },
                    ..Default::default()
                },
                models: Exp2Models::for_preset(preset),
            }),
            Experiment::Three => ExperimentConfig::Three(Config {
                experiment,
                preset,
                seed,
                datagen: run(size(preset, 10, 1000, 12_000), 500),
                routine: PickAndPlace::default(),
                models: Exp3Models::for_preset(preset),
            }),
        })
    }

    /// Parses a config (TOML) for `experiment` and validates it. Errors name the key (and for
    /// TOML errors, the line) at fault.
    pub fn from_toml(experiment: Experiment, text: &str) -> Result<Self> {
        let n = experiment.number();
        #[derive(Deserialize)]
        struct Which {
            experiment: Option<toml::Value>,
        }
        let which: Which = toml::from_str(text).context("not a valid experiment config (malformed TOML)")?;
        match which.experiment {
            Some(toml::Value::Integer(i)) if i == i64::from(n) => {}
            Some(toml::Value::Integer(i)) => bail!("the config is experiment {i}'s, not experiment {n}'s"),
            Some(other) => bail!("`experiment` must be the integer {n}, is {other}"),
            None => bail!("not a valid experiment config: missing field `experiment`"),
        }
        fn parse<R: DeserializeOwned, M: ModelsConfig>(text: &str) -> Result<Config<R, M>> {
            toml::from_str(text).context("not a valid experiment config")
        }
        let config = match experiment {
            Experiment::One => ExperimentConfig::One(parse(text)?),
            Experiment::Two => ExperimentConfig::Two(parse(text)?),
            Experiment::Three => ExperimentConfig::Three(parse(text)?),
        };
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML (what `config.toml` holds and `--print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("an experiment config serialises to TOML")
    }

    /// A config file of any experiment (a run directory's `config.toml`): the experiment its
    /// `experiment = N` names, parsed and validated; errors name the file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let named =
            text.parse::<toml::Table>().ok().and_then(|t| t.get("experiment").and_then(toml::Value::as_integer));
        let experiment = named.with_context(|| format!("{} names no experiment (`experiment = N`)", path.display()))?;
        let experiment = Experiment::from_number(experiment).with_context(|| format!("in {}", path.display()))?;
        ExperimentConfig::from_toml(experiment, &text).with_context(|| format!("in {}", path.display()))
    }

    /// Which experiment it is.
    pub fn experiment(&self) -> Experiment {
        each!(self, c => c.experiment)
    }

    /// The experiment's number.
    pub fn number(&self) -> u8 {
        self.experiment().number()
    }

    /// The preset it was made from.
    pub fn preset(&self) -> Preset {
        each!(self, c => c.preset)
    }

    /// The run seed.
    pub fn seed(&self) -> u64 {
        each!(self, c => c.seed)
    }

    /// Data generation's settings.
    pub fn datagen(&self) -> &RunConfig {
        each!(self, c => &c.datagen)
    }

    /// Data generation's settings, to edit.
    pub fn datagen_mut(&mut self) -> &mut RunConfig {
        each!(self, c => &mut c.datagen)
    }

    /// The routine, as data generation runs it.
    pub fn routine(&self) -> &dyn Routine {
        each!(self, c => &c.routine as &dyn Routine)
    }

    /// Whether this config differs from the preset it names.
    pub fn is_edited(&self) -> Result<bool> {
        Ok(*self != ExperimentConfig::new(self.experiment(), self.preset(), self.seed())?)
    }

    /// Checks every field a config file may get wrong; the error names the field.
    pub fn validate(&self) -> Result<()> {
        match self {
            ExperimentConfig::One(c) => c.validate(Experiment::One),
            ExperimentConfig::Two(c) => c.validate(Experiment::Two),
            ExperimentConfig::Three(c) => c.validate(Experiment::Three),
        }
    }
}
