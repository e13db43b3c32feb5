//! Experiment 3's model settings: the `[models]` table of its `config.toml`.

use crate::Preset;
use crate::config::{ModelsConfig, validate_fm_im};
use anyhow::Result;
use causarm_models::{FmConfig, ImConfig, TrainConfig};
use serde::{Deserialize, Serialize};

/// Experiment 3's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp3Models {
    /// Forward model architecture (eight heads: one per state group of the layout).
    pub fm: FmConfig,
    /// Forward model training (thesis: 60 epochs of Adam 1e-3).
    pub fm_train: TrainConfig,
    /// Monolithic inverse model architecture (outputs the joint actions and a_mgt).
    pub im: ImConfig,
    /// Monolithic inverse model training (thesis: 100 epochs of AdamW 1e-3, 0.004).
    pub im_train: TrainConfig,
    /// Cross-validation folds of the FM and the IM (of a 5-fold split by episode).
    pub folds: usize,
}

impl Exp3Models {
    /// The settings of a preset. `thesis`: the thesis's 60 FM epochs (Adam 1e-3) and 100 IM
    /// epochs (AdamW 1e-3, 0.004); below it this crate's FM recipe (Adam 3e-3, cosine decay) and
    /// the thesis's AdamW with batches of 256, as in experiment 2.
    pub fn for_preset(preset: Preset) -> Self {
        let size = |smoke: usize, quick: usize, thesis: usize| preset.pick(smoke, quick, thesis);
        let (fm_train, im_train) = match preset {
            Preset::Thesis => {
                (TrainConfig::thesis_fm(), TrainConfig { epochs: 100, ..TrainConfig::thesis_im_monolithic() })
            }
            _ => (
                TrainConfig { epochs: size(20, 40, 0), ..TrainConfig::default() },
                TrainConfig { epochs: size(2, 60, 0), batch_size: 256, ..TrainConfig::thesis_im_monolithic() },
            ),
        };
        Exp3Models { fm: FmConfig::default(), fm_train, im: ImConfig::default(), im_train, folds: 5 }
    }
}

impl Default for Exp3Models {
    /// The `quick` preset's settings.
    fn default() -> Self {
        Exp3Models::for_preset(Preset::Quick)
    }
}

impl ModelsConfig for Exp3Models {
    fn validate(&self) -> Result<()> {
        validate_fm_im(self.folds, &self.fm, &self.fm_train, &self.im, &self.im_train)
    }
}
