//! Experiment 3 (planning, Sections 4.4 and 5.3): the FM with its eight heads and the monolithic
//! IM over 5 folds (Table 5.4) on the pick-and-place data; the trajectory models of Table 5.5 on
//! an 80:20 split by episode (Tables 5.5 and 5.6); and beyond the thesis, their plans executed in
//! the simulator (open and closed loop, against the scripted routine and trivial planners, by
//! trajectory length), the padding tail (Eq. 4.10), and L_TM^(I) against the FM/IM-aided
//! L_TM^(II) (Alg. 4.2, Eq. 4.12) at three sizes of the training split.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the FM and IM stages and the order of all of them, each cached under `models/`;
//! * `tm`: the trajectory models' split and training jobs;
//! * `planning`: [`TmPlanner`] and the plans executed in the simulator;
//! * `report`: `metrics.json`, `report.md`, figures.

pub mod config;
mod figures;
mod planning;
mod policy;
mod report;
mod stages;
mod tm;

pub use config::{AidedSettings, Exp3Models, PlanSettings, PolicySettings, TmSettings};
pub use planning::TmPlanner;
pub use policy::FRESH_FIRST_INDEX;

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
