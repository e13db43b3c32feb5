//! The config of a run: one type per experiment ([`ExperimentConfig`]), each a [`Config`] of the
//! settings every experiment has (preset, seed, data generation) plus its routine and its models.
//! A new experiment stage adds fields to its own models type; a new experiment adds a variant.
//!
//! The config travels as TOML (`config.toml` in every run directory, `--print-config`,
//! `--config FILE`); [`ExperimentConfig::from_toml`] refuses an unknown key, a wrong experiment or
//! an impossible value with the field's name.

pub mod common;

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

impl ExperimentConfig {
    /// The config of experiment `n` at `preset` with `seed`.
    pub fn new(n: u8, preset: Preset, seed: u64) -> Result<Self> {
        let run =
            |episodes: u64, per_shard: u64| RunConfig { episodes, episodes_per_shard: per_shard.min(episodes), seed };
        fn size<T>(preset: Preset, smoke: T, quick: T, thesis: T) -> T {
            match preset {
                Preset::Smoke => smoke,
                Preset::Quick => quick,
                Preset::Thesis => thesis,
            }
        }
        Ok(match n {
            1 => ExperimentConfig::One(Config {
                experiment: 1,
                preset,
                seed,
                datagen: run(size(preset, 5, 50, 500), 10),
                routine: crate::experiment1::babbling_for_preset(preset),
                models: Exp1Models::for_preset(preset),
            }),
            2 => ExperimentConfig::Two(Config {
                experiment: 2,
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
            3 => ExperimentConfig::Three(Config {
                experiment: 3,
                preset,
                seed,
                datagen: run(size(preset, 10, 1000, 12_000), 500),
                routine: PickAndPlace::default(),
                models: Exp3Models::for_preset(preset),
            }),
            other => bail!("there is no experiment {other}; the thesis has experiments 1, 2 and 3"),
        })
    }

    /// Parses a config (TOML) for experiment `n` and validates it. Errors name the key (and for
    /// TOML errors, the line) at fault.
    pub fn from_toml(n: u8, text: &str) -> Result<Self> {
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
        let config = match n {
            1 => ExperimentConfig::One(parse(text)?),
            2 => ExperimentConfig::Two(parse(text)?),
            3 => ExperimentConfig::Three(parse(text)?),
            other => bail!("there is no experiment {other}; the thesis has experiments 1, 2 and 3"),
        };
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML (what `config.toml` holds and `--print-config` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("an experiment config serialises to TOML")
    }

    /// The experiment's number.
    pub fn number(&self) -> u8 {
        match self {
            ExperimentConfig::One(c) => c.experiment,
            ExperimentConfig::Two(c) => c.experiment,
            ExperimentConfig::Three(c) => c.experiment,
        }
    }

    /// The preset it was made from.
    pub fn preset(&self) -> Preset {
        self.common().0
    }

    /// The run seed.
    pub fn seed(&self) -> u64 {
        self.common().1
    }

    /// Data generation's settings.
    pub fn datagen(&self) -> &RunConfig {
        self.common().2
    }

    /// Data generation's settings, to edit.
    pub fn datagen_mut(&mut self) -> &mut RunConfig {
        match self {
            ExperimentConfig::One(c) => &mut c.datagen,
            ExperimentConfig::Two(c) => &mut c.datagen,
            ExperimentConfig::Three(c) => &mut c.datagen,
        }
    }

    /// The routine, as data generation runs it.
    pub fn routine(&self) -> &dyn Routine {
        match self {
            ExperimentConfig::One(c) => &c.routine,
            ExperimentConfig::Two(c) => &c.routine,
            ExperimentConfig::Three(c) => &c.routine,
        }
    }

    /// Whether this config differs from the preset it names.
    pub fn is_edited(&self) -> Result<bool> {
        Ok(*self != ExperimentConfig::new(self.number(), self.preset(), self.seed())?)
    }

    fn common(&self) -> (Preset, u64, &RunConfig) {
        match self {
            ExperimentConfig::One(c) => (c.preset, c.seed, &c.datagen),
            ExperimentConfig::Two(c) => (c.preset, c.seed, &c.datagen),
            ExperimentConfig::Three(c) => (c.preset, c.seed, &c.datagen),
        }
    }

    /// Checks every field a config file may get wrong; the error names the field.
    pub fn validate(&self) -> Result<()> {
        match self {
            ExperimentConfig::One(c) => c.validate(1),
            ExperimentConfig::Two(c) => c.validate(2),
            ExperimentConfig::Three(c) => c.validate(3),
        }
    }
}
