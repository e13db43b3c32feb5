//! Experiment 1's model settings: the `[models]` table of its `config.toml`.

use crate::Preset;
use crate::config::ModelsConfig;
use anyhow::{Context, Result};
use causarm_models::{FmConfig, ImConfig, OptimizerConfig, TrainConfig};
use serde::{Deserialize, Serialize};

/// Experiment 1's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp1Models {
    /// Forward model architecture.
    pub fm: FmConfig,
    /// Forward model training.
    pub fm_train: TrainConfig,
    /// Inverse model architecture (tanh; the ReLU variant swaps the activation).
    pub im: ImConfig,
    /// Monolithic IM with Adam (Table 5.2, row 2).
    pub im_adam_train: TrainConfig,
    /// Monolithic IM with AdamW (Table 5.2, row 1).
    pub im_adamw_train: TrainConfig,
    /// Base IM of the pre-computation approach.
    pub base_train: TrainConfig,
    /// Pre-network.
    pub pre_train: TrainConfig,
    /// Cross-validation folds.
    pub folds: usize,
    /// Fresh babbling trajectories for mental simulation (thesis: 30,000).
    pub mental_trajectories: u64,
    /// Steps of mental simulation (thesis: 10).
    pub mental_horizon: usize,
}

impl Exp1Models {
    /// The settings of a preset. `thesis` takes the thesis's epochs (Table 5.2; 60 for the FM).
    /// `quick` fits in about 15 minutes on 2 cores: the FM gets more epochs than the thesis's
    /// because it sees a tenth of the data, the inverse models fewer.
    pub fn for_preset(preset: Preset) -> Self {
        use Preset::*;
        let epochs = |smoke: usize, quick: usize, thesis: usize| match preset {
            Smoke => smoke,
            Quick => quick,
            Thesis => thesis,
        };
        let im_train = TrainConfig { epochs: epochs(2, 40, 100), ..TrainConfig::default() };
        // The thesis's AdamW(1e-3, 0.004); below the thesis preset with this crate's batches and
        // schedule, which suit the shorter runs.
        let adamw = match preset {
            Thesis => TrainConfig::thesis_im_monolithic(),
            _ => TrainConfig { optimizer: OptimizerConfig::adamw(1e-3, 0.004), ..TrainConfig::default() },
        };
        Exp1Models {
            fm: FmConfig::default(),
            fm_train: TrainConfig { epochs: epochs(2, 200, 60), ..TrainConfig::default() },
            im: ImConfig::default(),
            im_adam_train: im_train.clone(),
            im_adamw_train: TrainConfig { epochs: epochs(2, 40, 1000), ..adamw.clone() },
            base_train: im_train,
            pre_train: TrainConfig { epochs: epochs(2, 40, 4000), ..adamw },
            folds: 5,
            mental_trajectories: epochs(20, 3000, 30_000) as u64,
            mental_horizon: 10,
        }
    }
}

impl Default for Exp1Models {
    /// The `quick` preset's settings.
    fn default() -> Self {
        Exp1Models::for_preset(Preset::Quick)
    }
}

impl ModelsConfig for Exp1Models {
    fn validate(&self) -> Result<()> {
        anyhow::ensure!(
            (2..=5).contains(&self.folds),
            "models.folds must be 2 to 5 (the folds of a 5-fold split), is {}",
            self.folds
        );
        anyhow::ensure!(self.mental_horizon >= 1, "models.mental_horizon must be at least 1");
        anyhow::ensure!(self.mental_trajectories >= 1, "models.mental_trajectories must be at least 1");
        self.fm.validate().context("in models.fm")?;
        self.im.validate().context("in models.im")?;
        for (name, t) in [
            ("fm_train", &self.fm_train),
            ("im_adam_train", &self.im_adam_train),
            ("im_adamw_train", &self.im_adamw_train),
            ("base_train", &self.base_train),
            ("pre_train", &self.pre_train),
        ] {
            t.validate().with_context(|| format!("in models.{name}"))?;
        }
        Ok(())
    }
}
