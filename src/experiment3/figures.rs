//! Experiment 3's figures (PNG and SVG): the trajectory models' training curves, success and
//! step error against trajectory length, and planned against executed paths.

use super::planning::{Paths, PlanRun};
use super::tm::TmRun;
use anyhow::Result;
use causarm_plot::{LinePanel, Series, write_line_panels};
use std::path::Path;

/// Points a curve of `n` epochs is drawn with, at most (every epoch is in the records).
const CURVE_POINTS: usize = 200;

fn both(figures: &Path, stem: &str, panels: &[LinePanel], size: (u32, u32)) -> Result<()> {
    for ext in ["png", "svg"] {
        write_line_panels(panels, figures.join(format!("{stem}.{ext}")), size)?;
    }
    Ok(())
}

/// A training curve: the loss of each epoch, thinned to [`CURVE_POINTS`].
fn curve(name: String, losses: &[f64]) -> Series {
    let step = losses.len().div_ceil(CURVE_POINTS).max(1);
    let points = losses
        .iter()
        .enumerate()
        .filter(|(e, _)| e % step == 0 || e + 1 == losses.len())
        .map(|(e, &l)| ((e + 1) as f64, l, 0.0))
        .collect();
    Series { name, points }
}

/// The variants' training loss per epoch (L_TM^(I), standardised targets), one panel per cell
/// (four variants each); each legend entry ends with the variant's test loss. Then, where the
/// records hold them, the test split's L_TM^(I) after each epoch (`tm_test_curves`).
pub(super) fn tm_curves(figures: &Path, variants: &[TmRun]) -> Result<()> {
    let panels = |what: &str, losses: &dyn Fn(&TmRun) -> &[f64]| -> Vec<LinePanel> {
        let mut panels = Vec::new();
        for cell in ["LSTM", "GRU"] {
            let series: Vec<Series> = variants
                .iter()
                .filter(|v| v.config.cell.name() == cell && !losses(v).is_empty())
                .map(|v| {
                    let name = format!(
                        "#{} n_r {} d_r {} (test {:.3})",
                        v.variant,
                        v.config.layers,
                        v.config.units,
                        v.test.loss()
                    );
                    curve(name, losses(v))
                })
                .collect();
            if !series.is_empty() {
                panels.push(LinePanel {
                    title: format!("{cell} trajectory models: {what} L_TM^(I)"),
                    x_label: "epoch".into(),
                    y_label: "L_TM^(I), standardised".into(),
                    series,
                });
            }
        }
        panels
    };
    let training = panels("training", &|v| &v.report.epoch_losses);
    if !training.is_empty() {
        both(figures, "tm_loss_curves", &training, (620, 420))?;
    }
    let test = panels("test", &|v| &v.report.watched_losses);
    if !test.is_empty() {
        both(figures, TM_TEST_CURVES, &test, (620, 420))?;
    }
    Ok(())
}

/// The stem of the figure of the variants' test loss per epoch.
pub(super) const TM_TEST_CURVES: &str = "tm_test_curves";

/// The aided study's training curves: one panel per share of the training split, L_TM^(I) and
/// L_TM^(II) (its first epoch is L_TM^(I)).
pub(super) fn aided_curves(figures: &Path, runs: &[TmRun]) -> Result<()> {
    let mut shares: Vec<usize> = runs.iter().map(|r| r.train_episodes).collect();
    shares.dedup();
    let panels: Vec<LinePanel> = shares
        .iter()
        .map(|&n| LinePanel {
            title: format!("{n} training episodes"),
            x_label: "epoch".into(),
            y_label: "training loss".into(),
            series: runs
                .iter()
                .filter(|r| r.train_episodes == n)
                .map(|r| curve(r.loss.label().into(), &r.report.epoch_losses))
                .collect(),
        })
        .collect();
    if panels.is_empty() {
        return Ok(());
    }
    both(figures, "aided_loss_curves", &panels, (460, 380))
}

/// Success rate and mean effector step error against the episode's length (bins of
/// `bin_steps`), one series per run (at most four).
pub(super) fn by_length(figures: &Path, runs: &[(&str, &PlanRun)], bins: &[(usize, usize)]) -> Result<()> {
    let series = |value: &dyn Fn(&PlanRun, usize, usize) -> Option<f64>| -> Vec<Series> {
        runs.iter()
            .map(|(name, run)| Series {
                name: (*name).to_owned(),
                points: bins
                    .iter()
                    .filter_map(|&(lo, hi)| Some(((lo + hi) as f64 / 2.0, value(run, lo, hi)?, 0.0)))
                    .collect(),
            })
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    let success = series(&|run, lo, hi| super::analysis::bin_success(run, lo, hi));
    let error = series(&|run, lo, hi| super::analysis::bin_step_error(run, lo, hi));
    if success.is_empty() || error.is_empty() {
        return Ok(());
    }
    let panels = [
        LinePanel {
            title: "executed success against trajectory length".into(),
            x_label: "recorded steps T (bin centre)".into(),
            y_label: "success rate".into(),
            series: success,
        },
        LinePanel {
            title: "effector distance from the plan, per step".into(),
            x_label: "recorded steps T (bin centre)".into(),
            y_label: "mean distance [m]".into(),
            series: error,
        },
    ];
    both(figures, "success_by_length", &panels, (560, 400))
}

/// One figure per episode: the effector and the moved cube, planned against executed, seen from
/// above (x, y) and from the side (x, z), the cube's goal marked; returns the figures' stems.
pub(super) fn paths(figures: &Path, paths: &[Paths]) -> Result<Vec<String>> {
    let mut stems = Vec::new();
    for p in paths {
        let line = |name: &str, rows: &[[f64; 3]], axis: usize| Series {
            name: name.into(),
            points: rows.iter().map(|r| (r[0], r[axis], 0.0)).collect(),
        };
        let goal = |axis: usize| Series { name: "goal".into(), points: vec![(p.goal[0], p.goal[axis], 0.0)] };
        let mut panels = Vec::new();
        for (axis, view, y) in [(1, "top view", "y [m]"), (2, "side view", "z [m]")] {
            panels.push(LinePanel {
                title: format!("effector, {view}"),
                x_label: "x [m]".into(),
                y_label: y.into(),
                series: vec![line("planned", &p.planned_effector, axis), line("executed", &p.executed_effector, axis)],
            });
            panels.push(LinePanel {
                title: format!("moved cube, {view}"),
                x_label: "x [m]".into(),
                y_label: y.into(),
                series: vec![
                    line("planned", &p.planned_cube, axis),
                    line("executed", &p.executed_cube, axis),
                    goal(axis),
                ],
            });
        }
        let stem = format!("paths_episode{}", p.episode);
        both(figures, &stem, &panels, (380, 360))?;
        stems.push(stem);
    }
    Ok(stems)
}
