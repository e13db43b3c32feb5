//! Experiment 2 (simple intuitive physics, Section 5.2): the FM with its seven heads and the
//! monolithic IM over 5 folds (Table 5.3), knowledge extraction by DeepSHAP and KernelSHAP
//! (Figs. 5.2, 5.4, 5.5), the thesis's findings as measured checks, and, beyond the thesis, the
//! SHAP maps scored against interventions in the simulator.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the model, explanation and intervention stages, each cached under `models/`;
//! * [`reduce`]: the reduced layout (features both SHAP and the simulator call unrelated dropped);
//! * `report`: `metrics.json`, `report.md`, figures.

pub mod config;
mod figures;
pub mod reduce;
mod relations;
mod report;
mod results;
mod stages;

pub use config::{Exp2Models, ExplainConfig};
pub use stages::{background, inputs, npy_f64};

use crate::jobs::{Graph, REPORT, Scope};
use crate::pipeline::{Progress, RunDir, with_stage_context};
use crate::report::Headline;
use anyhow::Result;
use config::Exp2Config;

/// Experiment 2's jobs, after the data's (see [`crate::jobs`]).
pub fn graph(g: &mut Graph, config: &Exp2Config) {
    stages::graph(g, config);
}

/// Runs the model stages of experiment 2 on the data already in the run's `data/`, writes the
/// report, and returns its headline figures (the FM's and the IM's test errors of Table 5.3).
pub fn run_models(run: &RunDir, config: &Exp2Config, progress: Progress, scope: &Scope) -> Result<Vec<Headline>> {
    let rows = with_stage_context(run, config.seed, config.models.folds, progress, scope, |stage| {
        let cx = stages::Context { stage, config };
        let results = stages::run_stages(&cx)?;
        scope.compute(REPORT, false)?;
        report::write(run, config, cx.data, &results)
    })?;
    let folds = config.models.folds;
    Ok(vec![
        Headline::pick(
            &format!("FM test MAE ({folds} folds)"),
            &rows,
            &[("fm.effector_position.mae_m", "effector position"), ("fm.object_position.mae_m", "cube position")],
        )?,
        Headline::pick("IM test MAE", &rows, &[("im.joints.mae_rad", "joints"), ("im.magnet.mae", "magnet")])?,
    ])
}
