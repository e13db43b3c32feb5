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
//! * `analysis`: figures computed from the results (by trajectory length, the best variant);
//! * `report`: `metrics.json`, `report.md`, figures.

mod analysis;
pub mod config;
mod figures;
mod planning;
mod policy;
mod report;
mod stages;
mod timed;
mod tm;

pub use config::{AidedSettings, Exp3Models, PlanSettings, PolicySettings, TmSettings, VariantEpochs};
pub use planning::TmPlanner;
pub use policy::FRESH_FIRST_INDEX;

use crate::jobs::{Graph, REPORT, Scope};
use crate::pipeline::{Progress, RunDir, with_stage_context};
use crate::report::{Headline, Row};
use anyhow::Result;
use config::Exp3Config;
use planning::{PlanResults, PlanRun, PlannerKind, RunMode};

/// Experiment 3's jobs, after the data's (see [`crate::jobs`]).
pub fn graph(g: &mut Graph, config: &Exp3Config) {
    stages::graph(g, config);
}

/// Runs the model stages of experiment 3 on the data already in the run's `data/`, writes the
/// report, and returns its headline figures (the planners' executed success).
pub fn run_models(run: &RunDir, config: &Exp3Config, progress: Progress, scope: &Scope) -> Result<Vec<Headline>> {
    with_stage_context(run, config.seed, config.models.folds, progress, scope, |stage| {
        let cx = config::Context { stage, config };
        let results = stages::run_stages(&cx)?;
        scope.compute(REPORT, false)?;
        report::write(run, config, cx.data, &results)?;
        Ok(headline(&results.plans))
    })
}

/// Each planner's executed success in closed loop (in open loop where it has no closed-loop run),
/// as the report's rows `plan.<planner>.<mode>.success`: the trajectory models on one line, the
/// other planners on the next.
fn headline(plans: &PlanResults) -> Vec<Headline> {
    let runs = &plans.runs;
    let closed = |r: &&PlanRun| r.mode == RunMode::Closed;
    let shown = runs.iter().filter(|r| {
        closed(r) || (r.mode == RunMode::Open && !runs.iter().any(|c| closed(&c) && c.planner == r.planner))
    });
    let (mut tms, mut others) = (Vec::new(), Vec::new());
    for r in shown {
        let label =
            if r.mode == RunMode::Closed { r.planner.name() } else { format!("{} (open loop)", r.planner.name()) };
        let row = Row::new(&format!("plan.{}.{}.success", r.planner.name(), r.mode.name()), &label, r.success_rate())
            .unit("share");
        if matches!(r.planner, PlannerKind::Tm(_)) { tms.push(row) } else { others.push(row) }
    }
    let episodes = plans.executed.len();
    [
        (format!("executed success, closed loop ({episodes} test episodes)"), tms),
        ("other planners, closed loop".into(), others),
    ]
    .into_iter()
    .filter(|(_, figures)| !figures.is_empty())
    .map(|(title, figures)| Headline { title, figures })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(planner: serde_json::Value, mode: &str, successes: &[bool]) -> serde_json::Value {
        let episodes: Vec<_> = successes
            .iter()
            .enumerate()
            .map(|(i, &success)| {
                serde_json::json!({
                    "episode": i, "length": 10, "success": success, "stacking": false, "cube_error_m": 0.01,
                    "steps": 10, "effector_step_error_m": null, "cube_step_error_m": null, "ended_early": false,
                })
            })
            .collect();
        serde_json::json!({ "planner": planner, "mode": mode, "episodes": episodes, "paths": [], "wall_s": 1.0 })
    }

    #[test]
    fn the_headline_gives_each_planners_closed_loop_success() {
        let plans: PlanResults = serde_json::from_value(serde_json::json!({
            "executed": [0, 1, 2, 3],
            "runs": [
                run(serde_json::json!({"tm": "v1"}), "open", &[true, false, false, false]),
                run(serde_json::json!({"tm": "v1"}), "closed", &[true, true, false, false]),
                run(serde_json::json!({"tm": "v1"}), "replan", &[true, true, true, false]),
                run(serde_json::json!("recorded_oracle"), "closed", &[true, true, true, true]),
                run(serde_json::json!("one_step"), "open", &[false, false, false, false]),
            ],
            "padding": [], "data_joint_norm": 0.1, "routine_success": null, "wall_s": 2.0,
        }))
        .unwrap();
        let lines: Vec<String> = headline(&plans).iter().map(ToString::to_string).collect();
        assert_eq!(
            lines,
            [
                "executed success, closed loop (4 test episodes): tm_v1 50%",
                "other planners, closed loop: recorded_oracle 100%, one_step (open loop) 0%",
            ]
        );
        assert_eq!(headline(&plans)[0].figures[0].key, "plan.tm_v1.closed.success");
    }
}
