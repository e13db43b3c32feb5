//! Experiment 2 (simple intuitive physics, Section 5.2): the FM with its seven heads and the
//! monolithic IM over 5 folds (Table 5.3), knowledge extraction by DeepSHAP and KernelSHAP
//! (Figs. 5.2, 5.4, 5.5), the thesis's findings as measured checks, and, beyond the thesis, the
//! SHAP maps scored against interventions in the simulator.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the model, explanation and intervention stages, each cached under `models/`;
//! * `report`: `metrics.json`, `report.md`, figures.

pub mod config;
mod report;
mod stages;

pub use config::{Exp2Models, ExplainConfig};
pub use stages::{background, inputs, npy_f64};

use crate::config::Exp2Config;
use crate::pipeline::{Progress, RunDir, StageContext};
use anyhow::{Context, Result};
use causarm_dataset::Dataset;
use causarm_models::{FoldSplit, default_device};

/// Runs the model stages of experiment 2 on the data already in the run's `data/`, and writes the
/// report.
pub fn run_models(run: &RunDir, config: &Exp2Config, progress: Progress) -> Result<()> {
    let device = default_device();
    let data = Dataset::open(run.data()).context("opening the experiment's data")?.transitions()?;
    let folds = FoldSplit::five_by_episode(config.seed).folds(&data)?;
    let folds = &folds[..config.models.folds.min(folds.len())];
    let stage = StageContext { run, data: &data, folds, device: &device, progress };
    let cx = stages::Context { stage, config };
    let results = stages::run_stages(&cx)?;
    report::write(run, config, &data, &results)
}
