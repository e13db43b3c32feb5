//! Experiment 3's report: Table 5.4 and the IM beside the thesis with no-change baselines.

use super::Exp3Config;
use super::stages::Results;
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{Markdown, fm_im_rows, metrics_json, no_change_rows, run_facts, zero_action_rows};
use anyhow::Result;
use causarm_dataset::Transitions;

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_3]`).
const THESIS: &str = "experiment_3";

/// Writes `metrics.json` and `report.md` of experiment 3.
pub(super) fn write(run: &RunDir, config: &Exp3Config, data: &Transitions, results: &Results) -> Result<()> {
    let m = &config.models;
    let mut rows = fm_im_rows(&results.fm.cv, &results.im.cv, &data.layout, THESIS)?;
    rows.extend(no_change_rows(data));
    rows.extend(zero_action_rows(data));

    let (mut facts, mut run_info) = run_facts(run, &crate::ExperimentConfig::Three(config.clone()))?;
    let extra = serde_json::json!({
        "transitions": data.len(), "fm_epochs": m.fm_train.epochs, "im_epochs": m.im_train.epochs,
        "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s,
    });
    run_info.extend(extra.as_object().into_iter().flatten().map(|(k, v)| (k.clone(), v.clone())));
    write_atomic(&run.join("metrics.json"), metrics_json(&rows, serde_json::Value::Object(run_info)))?;

    let mut md = Markdown::new("Experiment 3: planning (KUKA iiwa, magnet, two cubes, pick-and-place)");
    facts.extend([
        (
            "data",
            format!(
                "{} transitions from {} pick-and-place episodes (thesis: 12,000 episodes of 13 to 30 steps)",
                data.len(),
                config.datagen.episodes
            ),
        ),
        ("validation", format!("{}-fold cross-validation by episode", m.folds)),
        (
            "FM",
            format!(
                "trunk {:?}, heads {:?}, {:?}; {} epochs ({:.0} s for all folds and the all-data FM)",
                m.fm.trunk, m.fm.head, m.fm.activation, m.fm_train.epochs, results.fm.wall_s
            ),
        ),
        (
            "IM",
            format!(
                "monolithic, hidden {:?}, {} epochs of {:?} ({:.0} s)",
                m.im.hidden, m.im_train.epochs, m.im_train.optimizer.kind, results.im.wall_s
            ),
        ),
    ]);
    md.facts(&facts);
    md.section("Forward and inverse models (Table 5.4; MAE, mean ± sd over folds)")
        .paragraph(
            "Rotation errors are on wrapped differences. The baselines, over all transitions: the FM's predicts \
             s(t+1) = s(t), the IM's a(t) = 0.",
        )
        .rows(&rows);
    write_atomic(&run.join("report.md"), md.finish())
}
