//! Experiment 1's report: `metrics.json`, `report.md` and the mental-simulation figure.

use super::Exp1Config;
use super::stages::{AssemblyColumn, Results};
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{Markdown, Row, metrics_json, no_change_rows, over_folds};
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_explain::{LinePanel, Series, write_line_panels};
use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS};
use causarm_layout::stats::mean_std;
use causarm_models::CvReport;

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_1]`).
const THESIS: &str = "experiment_1";

/// The table rows of Table 5.2 and the FM, in report order.
fn model_rows(results: &Results) -> Result<Vec<Row>> {
    let Results { fm, im, floor, .. } = results;
    let thesis = |k: &str| format!("{THESIS}.{k}");
    // (metrics key, label, cross-validation, head, thesis key, unit)
    let cv_rows: [(&str, &str, &CvReport, &str, Option<&str>, &str); 6] = [
        (
            "fm.effector_position.mae_m",
            "FM effector position MAE",
            &fm.cv,
            EFFECTOR_POSITION,
            Some("fm_mae_effector_m"),
            "m",
        ),
        ("fm.joints.mae_rad", "FM joints MAE", &fm.cv, JOINTS, Some("fm_mae_joints_rad"), "rad"),
        (
            "im.monolithic_adam.mae_rad",
            "IM monolithic, Adam (note 1)",
            &im.monolithic_adam,
            JOINTS,
            Some("im_monolithic_adam_mae_rad"),
            "rad",
        ),
        (
            "im.monolithic_adamw.mae_rad",
            "IM monolithic, AdamW",
            &im.monolithic_adamw,
            JOINTS,
            Some("im_monolithic_adamw_mae_rad"),
            "rad",
        ),
        ("im.monolithic_relu.mae_rad", "IM monolithic, ReLU, Adam", &im.monolithic_relu, JOINTS, None, "rad"),
        ("im.pre_network.mae_rad", "pre-network theta(t+1)", &im.pre_network, JOINTS, Some("im_prenet_mae_rad"), "rad"),
    ];
    let mut rows = Vec::new();
    for (key, label, cv, head, thesis_key, unit) in cv_rows {
        let (m, s) = over_folds(cv, head)?;
        rows.push(Row::new(key, label, m, Some(s), thesis_key.map(thesis).as_deref(), unit));
    }
    // (metrics key, label, column, thesis key, a baseline?)
    let assembly_rows = [
        (
            "im.assembly.mae_rad",
            "IM assembly (pre-network + base)",
            AssemblyColumn::Assembly,
            "im_assembly_mae_rad",
            false,
        ),
        (
            "im.base_true_theta.mae_rad",
            "base IM given the true theta(t+1) (note 1)",
            AssemblyColumn::BaseTrueTheta,
            "im_monolithic_adam_mae_rad",
            false,
        ),
        (
            "im.base_theta_zero.mae_rad",
            "base IM, theta(t+1) = 0",
            AssemblyColumn::ThetaZero,
            "im_theta_zero_mae_rad",
            true,
        ),
        (
            "im.base_theta_sampled.mae_rad",
            "base IM, theta(t+1) sampled",
            AssemblyColumn::ThetaSampled,
            "im_theta_sampled_mae_rad",
            true,
        ),
    ];
    for (key, label, column, thesis_key, baseline) in assembly_rows {
        let per_fold = im.assembly.iter().map(|m| m[column as usize].try_mae(JOINTS)).collect::<Result<Vec<_>, _>>()?;
        let (m, s) = mean_std(&per_fold);
        let row = Row::new(key, label, m, Some(s), Some(&thesis(thesis_key)), "rad");
        rows.push(if baseline { row.baseline() } else { row });
    }
    rows.push(Row::new(
        "im.floor.given_state.mae_rad",
        "floor: best linear-Gaussian a(t) from theta(t) alone",
        floor.given_state,
        None,
        None,
        "rad",
    ));
    rows.push(Row::new(
        "im.floor.given_state_and_effector.mae_rad",
        "floor: best linear-Gaussian a(t) from theta(t), ef(t+1) (note 2)",
        floor.given_state_and_effector,
        None,
        None,
        "rad",
    ));
    Ok(rows)
}

/// E(1), E(5), E(10) per head.
fn mental_rows(results: &Results) -> Vec<Row> {
    let mut rows = Vec::new();
    for head in &results.mental.heads {
        for k in [1usize, 5, 10] {
            if let (Some(m), Some(s)) = (head.mean.get(k - 1), head.std.get(k - 1)) {
                rows.push(Row::new(
                    &format!("mental.{}.e{k}", head.group),
                    &format!("E({k}) {}", head.group),
                    *m,
                    Some(*s),
                    None,
                    &head.unit,
                ));
            }
        }
    }
    rows
}

fn mental_figure(run: &RunDir, results: &Results) -> Result<()> {
    let figures = run.figures()?;
    let panels: Vec<LinePanel> = results
        .mental
        .heads
        .iter()
        .map(|h| LinePanel {
            title: format!("mental simulation: {}", h.group),
            x_label: "steps ahead k".into(),
            y_label: format!("MAE [{}]", h.unit),
            series: vec![Series {
                name: "E(k) ± 1 sd".into(),
                points: (0..h.mean.len()).map(|k| ((k + 1) as f64, h.mean[k], h.std[k])).collect(),
            }],
        })
        .collect();
    for ext in ["png", "svg"] {
        write_line_panels(&panels, figures.join(format!("mental_simulation.{ext}")), (560, 400))?;
    }
    Ok(())
}

/// Writes `metrics.json`, `report.md` and the figures of experiment 1.
pub(super) fn write(run: &RunDir, config: &Exp1Config, data: &Transitions, results: &Results) -> Result<()> {
    let m = &config.models;
    let mut rows = model_rows(results)?;
    rows.extend(no_change_rows(data));
    let mental = mental_rows(results);
    mental_figure(run, results)?;

    let edited = crate::ExperimentConfig::One(config.clone()).is_edited()?;
    let all: Vec<Row> = rows.iter().chain(&mental).cloned().collect();
    let run_info = serde_json::json!({
        "experiment": 1, "run": run.name(), "preset": config.preset, "preset_edited": edited, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes,
        "fm_epochs": m.fm_train.epochs, "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s,
        "mental_windows": results.mental.windows, "threads": causarm_models::cpu_threads(),
    });
    write_atomic(&run.join("metrics.json"), metrics_json(&all, run_info))?;

    let mut md = Markdown::new("Experiment 1: learning kinematics (Franka Panda, motor babbling)");
    md.facts(&[
        ("run", format!("`{}`", run.name())),
        ("config", format!("the `{}` preset{}", config.preset.name(), if edited { ", edited" } else { "" })),
        ("seed", config.seed.to_string()),
        (
            "data",
            format!(
                "{} transitions from {} babbling episodes (thesis: 500,000 steps)",
                data.len(),
                config.datagen.episodes
            ),
        ),
        ("validation", format!("{}-fold cross-validation by episode", m.folds)),
        (
            "FM",
            format!(
                "trunk {:?}, heads {:?}, {:?}, predicting the change of state: {}; {} epochs ({:.0} s for all folds)",
                m.fm.trunk, m.fm.head, m.fm.activation, m.fm.predict_delta, m.fm_train.epochs, results.fm.wall_s
            ),
        ),
        (
            "inverse models",
            format!(
                "{} epochs (Adam), {} (AdamW), pre-network {} ({:.0} s for all IM rows)",
                m.im_adam_train.epochs, m.im_adamw_train.epochs, m.pre_train.epochs, results.im.wall_s
            ),
        ),
        (
            "joint targets",
            "drawn from Table 5.1's ranges and clipped to the Panda's official limits, which are ~0.07 rad \
             narrower at each end"
                .into(),
        ),
    ]);
    md.section("Forward and inverse models (5-fold MAE, mean ± sd over folds)")
        .rows(&rows)
        .notes(&notes(config, results));
    md.section("Mental simulation (Fig. 5.1)")
        .paragraph(&format!(
            "{} windows of {} steps from fresh babbling trajectories; E(k) = mean over windows of the MAE k steps \
             ahead (Eq. 5.2), ± its standard deviation.",
            results.mental.windows, results.mental.horizon
        ))
        .rows(&mental)
        .figure("mental simulation", "figures/mental_simulation.png");
    write_atomic(&run.join("report.md"), md.finish())
}

fn notes(config: &Exp1Config, results: &Results) -> Vec<String> {
    let floor = &results.floor;
    let residual =
        if config.models.im.residual { "`im.residual = true`" } else { "not so here: `im.residual = false`" };
    vec![
        "Table 5.2 lists 9.594e-4 rad under \"Monolithic\" as \"Base, 100 epochs, Adam\", but the text says the \
         monolithic IM was trained with AdamW (0.0120) and that the pre-computation approach \"uses a base IM \
         trained first using Adam\". We read 9.594e-4 as that base IM, which is given the true theta(t+1), and \
         list it beside both rows."
            .into(),
        format!(
            "The monolithic IM sees ef(t+1) (3 numbers) but must give 8 joint changes. Linearised at theta(t), \
             ef(t+1) fixes 3 directions of a(t) and leaves 4 free, so with a(t) Gaussian given theta(t) the best \
             possible MAE is {with:.3e} rad ({samples} transitions; {alone:.3e} from theta(t) alone). It is an \
             estimate, not a strict bound (the actions are not exactly Gaussian nor the kinematics linear), but it \
             says that the thesis's 0.0120 implies smaller or more predictable actions than ours (our mean |a(t)| \
             is the joints' no-change error above). See `docs/metrics.md`.",
            with = floor.given_state_and_effector,
            samples = floor.samples,
            alone = floor.given_state,
        ),
        format!(
            "Our pre-network predicts theta(t+1) as theta(t) plus a learned change ({residual}), which is the same \
             function as the monolithic IM's a(t); with the same optimiser, epochs and seed as the AdamW row, its \
             errors are then the same. The assembly adds the base IM's error on top."
        ),
    ]
}
