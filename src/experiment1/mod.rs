//! Experiment 1 (learning kinematics, Section 5.1): the FM with 5-fold cross-validation, the
//! inverse-model rows of Table 5.2, mental simulation (Fig. 5.1), the inverse-model floor, and the
//! report.
//!
//! * [`config`]: the `[models]` settings and their presets;
//! * `stages`: the model stages, each cached under `models/`;
//! * [`floor`]: how well any monolithic inverse model can do on these data (beyond the thesis);
//! * `report`: `metrics.json`, `report.md`, figures; a second data variant side by side.

mod compare;
pub mod config;
pub mod floor;
mod report;
mod stages;

pub use config::{DataVariant, Exp1Models, babbling_for_preset};
pub use floor::{ImFloor, im_floor};

use crate::ExperimentConfig;
use crate::jobs::{Graph, Job, REPORT, Scope};
use crate::pipeline::{Progress, RunDir, Task, with_stage_context, write_atomic};
use crate::report::{Headline, Row};
use anyhow::{Context, Result};
use config::Exp1Config;

/// Runs the model stages of experiment 1 on the data already in the run's `data/`, writes the
/// report, and returns its headline figures (the FM's and the IMs' test errors of Table 5.2). With
/// a [`DataVariant`] in the config, its data are made in `variants/<name>/` first and go through
/// the same stages there; the run's report then sets both side by side.
///
/// As one job of the run's graph ([`Scope::only`]), the data variant is the job `variant` (its
/// data, stages and report in its folder), needed only by the run's report.
pub fn run_models(run: &RunDir, config: &Exp1Config, progress: Progress, scope: &Scope) -> Result<Vec<Headline>> {
    let beside = match &config.models.variant {
        Some(variant) if scope.wants(VARIANT_JOB) => Some(run_variant(run, config, variant, progress)?),
        _ => None,
    };
    if scope.target() == Some(VARIANT_JOB) {
        scope.finished([VARIANT_JOB])?;
    }
    let outcome = run_data(run, config, progress, scope, report::Part::Run(beside.as_ref()))?;
    headline(&outcome.rows, config.models.folds)
}

/// The job that makes the data variant's folder whole (data, stages, report).
const VARIANT_JOB: &str = "variant";

/// Experiment 1's jobs, after the data's (see [`crate::jobs`]).
pub fn graph(g: &mut Graph, config: &Exp1Config) {
    stages::graph(g, config);
    if let Some(variant) = &config.models.variant {
        // Its data, stages and report (written last) in its folder, as long as the run's own.
        let cost = g.total_cost_s();
        let files = ["variants/".to_owned(), format!("variants/{}/report.md", variant.name)];
        g.add("variant", vec![Job::new(VARIANT_JOB, &files, cost)], &[]);
    }
}

/// The FM's and the IMs' test errors over the folds, from the report's rows.
fn headline(rows: &[Row], folds: usize) -> Result<Vec<Headline>> {
    Ok(vec![
        Headline::pick(
            &format!("FM test MAE ({folds} folds)"),
            rows,
            &[("fm.effector_position.mae_m", "effector position"), ("fm.joints.mae_rad", "joints")],
        )?,
        Headline::pick(
            "IM test MAE, joints",
            rows,
            &[("im.monolithic_adam.mae_rad", "monolithic"), ("im.assembly.mae_rad", "assembly")],
        )?,
    ])
}

/// The stages and the report of the data in `run`'s `data/`.
fn run_data(
    run: &RunDir,
    config: &Exp1Config,
    progress: Progress,
    scope: &Scope,
    part: report::Part,
) -> Result<compare::Outcome> {
    with_stage_context(run, config.seed, config.models.folds, progress, scope, |stage| {
        let cx = stages::Context { stage, config };
        let results = stages::run_stages(&cx)?;
        scope.compute(REPORT, false)?;
        report::write(run, config, cx.data, &results, part)
    })
}

/// A data variant in its own run directory `variants/<name>/`: its config (the run's, with the
/// variant's routine and no variant of its own), data, stages and report.
fn run_variant(
    run: &RunDir,
    config: &Exp1Config,
    variant: &DataVariant,
    progress: Progress,
) -> Result<compare::Beside> {
    let dir = RunDir::new(run.join("variants").join(&variant.name));
    let own = Exp1Config {
        routine: variant.routine.clone(),
        models: Exp1Models { variant: None, ..config.models.clone() },
        ..config.clone()
    };
    std::fs::create_dir_all(dir.root()).with_context(|| format!("cannot create {}", dir.root().display()))?;
    write_atomic(&dir.join("config.toml"), ExperimentConfig::One(own.clone()).to_toml())?;
    let bar = progress(&Task::new(&format!("datagen {}", variant.name), own.datagen.episodes, "episodes"));
    causarm_datagen::generate(&own.routine, &dir.data(), &own.datagen, &*bar)
        .with_context(|| format!("data generation into {}", dir.data().display()))?;
    let outcome = run_data(&dir, &own, progress, &Scope::all(), report::Part::Variant(variant))?;
    Ok(compare::Beside { variant: variant.clone(), outcome })
}
