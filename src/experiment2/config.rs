//! Experiment 2's model settings: the `[models]` table of its `config.toml`.

use crate::Preset;
use crate::config::common::{Config, ModelsConfig, validate_fm_im};
use anyhow::{Result, ensure};
use causarm_datagen::MagnetPlay;
use causarm_models::{FmConfig, ImConfig, TrainConfig};
use serde::{Deserialize, Serialize};

/// Experiment 2: simple intuitive physics (KUKA iiwa, magnet, one cube).
pub type Exp2Config = Config<MagnetPlay, Exp2Models>;

/// Experiment 2's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp2Models {
    /// Forward model architecture (seven heads: one per state group of the layout).
    pub fm: FmConfig,
    /// Forward model training.
    pub fm_train: TrainConfig,
    /// Monolithic inverse model architecture (outputs the joint actions and a_mgt).
    pub im: ImConfig,
    /// Monolithic inverse model training (AdamW, as the thesis; below the thesis preset with a
    /// cosine decay from 3e-3).
    pub im_train: TrainConfig,
    /// Cross-validation folds (of a 5-fold split by episode).
    pub folds: usize,
    /// Knowledge extraction.
    pub explain: ExplainConfig,
}

/// Knowledge extraction (Section 4.3) on the FM of fold 0: rows of its held-out split explained
/// against a background of its training rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExplainConfig {
    /// Held-out rows explained by DeepSHAP (thesis: 200), evenly spaced over fold 0's test split.
    pub rows: usize,
    /// Background rows for DeepSHAP, drawn from fold 0's training split (thesis: 10,000).
    pub background_rows: usize,
    /// The first this many of the explained rows are also explained by KernelSHAP.
    pub kernel_rows: usize,
    /// KernelSHAP's background, drawn from DeepSHAP's.
    pub kernel_background_rows: usize,
    /// KernelSHAP's coalitions per row (`None`: shap's "auto", 2 M + 2048).
    pub kernel_samples: Option<usize>,
    /// Seeds the background draws and KernelSHAP's coalitions.
    pub seed: u64,
}

impl Exp2Models {
    /// The settings of a preset. `thesis`: the thesis's 100 FM epochs (Adam 1e-3) and 1,000 IM
    /// epochs (AdamW 1e-3, 0.004), 10,000 background rows; `quick` (200 episodes, a twentieth of
    /// the thesis's data) fits in 15 minutes on 2 cores with this crate's recipe (Adam or AdamW
    /// from 3e-3, cosine decay) and explains as the thesis did (200 rows against 10,000 background
    /// rows; KernelSHAP on all 200 against 100); `smoke` runs in seconds.
    pub fn for_preset(preset: Preset) -> Self {
        let size = |smoke: usize, quick: usize, thesis: usize| preset.pick(smoke, quick, thesis);
        // Below the thesis preset: this crate's recipes (Adam, and AdamW for the IM, from 3e-3 with
        // a cosine decay): at quick size the IM's joints reach 7.6e-3 rad where the thesis's
        // constant AdamW 1e-3 gave 8.6e-3, and its magnet action 9.5e-6 where it gave 4.3e-4.
        let (fm_train, im_train) = match preset {
            Preset::Thesis => {
                (TrainConfig { epochs: 100, ..TrainConfig::thesis_fm() }, TrainConfig::thesis_im_monolithic())
            }
            _ => (
                TrainConfig { epochs: size(20, 60, 0), ..TrainConfig::default() },
                TrainConfig { epochs: size(2, 200, 0), ..TrainConfig::inverse_model() },
            ),
        };
        Exp2Models {
            fm: FmConfig::experiment_2(),
            fm_train,
            im: ImConfig::default(),
            im_train,
            folds: 5,
            explain: ExplainConfig {
                rows: size(40, 200, 200),
                background_rows: size(100, 10_000, 10_000),
                kernel_rows: size(2, 200, 200),
                kernel_background_rows: size(10, 100, 100),
                kernel_samples: if preset == Preset::Smoke { Some(64) } else { None },
                seed: 0,
            },
        }
    }
}

impl Default for Exp2Models {
    /// The `quick` preset's settings.
    fn default() -> Self {
        Exp2Models::for_preset(Preset::Quick)
    }
}

impl ModelsConfig for Exp2Models {
    fn validate(&self) -> Result<()> {
        validate_fm_im(self.folds, &self.fm, &self.fm_train, &self.im, &self.im_train)?;
        let e = &self.explain;
        ensure!(e.rows >= 2, "models.explain.rows must be at least 2, is {}", e.rows);
        ensure!(e.background_rows >= 1, "models.explain.background_rows must be at least 1");
        ensure!(
            (1..=e.rows).contains(&e.kernel_rows),
            "models.explain.kernel_rows must be 1 to models.explain.rows ({}), is {}",
            e.rows,
            e.kernel_rows
        );
        ensure!(
            (1..=e.background_rows).contains(&e.kernel_background_rows),
            "models.explain.kernel_background_rows must be 1 to models.explain.background_rows ({}), is {}",
            e.background_rows,
            e.kernel_background_rows
        );
        ensure!(e.kernel_samples != Some(0), "models.explain.kernel_samples must be at least 1 (or absent)");
        Ok(())
    }
}
