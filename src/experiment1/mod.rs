//! Experiment 1 (learning kinematics, Section 5.1): the FM with 5-fold cross-validation, the
//! inverse-model rows of Table 5.2, mental simulation (Fig. 5.1), the inverse-model floor, and the
//! report.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the model stages, each cached under `models/`;
//! * [`floor`]: how well any monolithic inverse model can do on these data (beyond the thesis);
//! * `report`: `metrics.json`, `report.md`, figures.

pub mod config;
pub mod floor;
mod report;
mod stages;

pub use config::Exp1Models;
pub use floor::{ImFloor, im_floor};

use crate::config::Exp1Config;
use crate::pipeline::{Progress, RunDir, StageContext};
use anyhow::{Context, Result};
use causarm_dataset::Dataset;
use causarm_models::{FoldSplit, default_device};

/// Runs the model stages of experiment 1 on the data already in the run's `data/`, and writes the
/// report.
pub fn run_models(run: &RunDir, config: &Exp1Config, progress: Progress) -> Result<()> {
    let device = default_device();
    let data = Dataset::open(run.data()).context("opening the experiment's data")?.transitions()?;
    let folds = FoldSplit::five_by_episode(config.seed).folds(&data)?;
    let folds = &folds[..config.models.folds.min(folds.len())];
    let stage = StageContext { run, data: &data, folds, device: &device, progress };
    let cx = stages::Context { stage, config };
    let results = stages::run_stages(&cx)?;
    report::write(run, config, &data, &results)
}
