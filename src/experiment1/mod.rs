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
use crate::pipeline::{Progress, RunDir, with_stage_context};
use anyhow::Result;

/// Runs the model stages of experiment 1 on the data already in the run's `data/`, and writes the
/// report.
pub fn run_models(run: &RunDir, config: &Exp1Config, progress: Progress) -> Result<()> {
    with_stage_context(run, config.seed, config.models.folds, progress, |stage| {
        let cx = stages::Context { stage, config };
        let results = stages::run_stages(&cx)?;
        report::write(run, config, cx.data, &results)
    })
}
