//! Experiment 3 (planning, Section 5.3): the FM with its eight heads and the monolithic IM over 5
//! folds (Table 5.4) on the pick-and-place data.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the model stages, each cached under `models/`;
//! * `report`: `metrics.json`, `report.md`, figures.

pub mod config;
mod report;
mod stages;

pub use config::Exp3Models;

use crate::config::Exp3Config;
use crate::pipeline::{Progress, RunDir, with_stage_context};
use anyhow::Result;

/// Runs the model stages of experiment 3 on the data already in the run's `data/`, and writes the
/// report.
pub fn run_models(run: &RunDir, config: &Exp3Config, progress: Progress) -> Result<()> {
    with_stage_context(run, config.seed, config.models.folds, progress, |stage| {
        let cx = stages::Context { stage, config };
        let results = stages::run_stages(&cx)?;
        report::write(run, config, cx.data, &results)
    })
}
