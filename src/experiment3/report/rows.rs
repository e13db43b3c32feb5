//! Experiment 3's report rows, table by table: the models beside Tables 5.4-5.6, the executed
//! plans by planner, mode and length, the padding tail, the aided study.

use super::super::analysis::{bin_step_error, bin_success, length_bins, median, run_of};
use super::super::planning::{EpisodeRun, PlanRun, PlannerKind, RunMode};
use super::super::stages::Results;
use super::super::tm::{TmLoss, TmRun};
use super::robot::planner_label;
use crate::report::{Row, fm_im_rows, mae_suffix, no_change_rows, zero_action_rows};
use crate::thesis::Thesis;
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::Metrics;

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_3]`).
const THESIS: &str = "experiment_3";

/// Table 5.5's overall L_TM^(I) of variant `id`, when the thesis has that variant.
pub(super) fn thesis_variant_loss(id: usize) -> Option<f64> {
    Thesis::get().experiment_3.tm_variants.iter().find(|v| v.id == id as u64).map(|v| v.loss)
}

/// Per-head MAE rows of `metrics` under `prefix` (`<prefix>.<group>.mae<suffix>`), beside the
/// thesis's `thesis_prefix<group><suffix>` where given.
fn head_rows(metrics: &Metrics, prefix: &str, label: &str, thesis_prefix: Option<&str>) -> Vec<Row> {
    metrics
        .groups
        .iter()
        .map(|g| {
            let suffix = mae_suffix(&g.unit);
            let thesis = thesis_prefix.map(|t| format!("{t}{}{suffix}", g.group));
            let key = format!("{prefix}.{}.mae{suffix}", g.group);
            Row::new(&key, &format!("{label} {} MAE", g.group), g.mae).unit(&g.unit).thesis_opt(thesis.as_deref())
        })
        .collect()
}

/// The rows of one executed run: success, median final cube error, mean step errors, and by
/// length.
fn plan_rows(run: &PlanRun, label: &str, bins: &[(usize, usize)]) -> Vec<Row> {
    let key = format!("plan.{}.{}", run.planner.name(), run.mode.name());
    let n = run.episodes.len();
    let mean = |f: fn(&EpisodeRun) -> Option<f64>| {
        let v: Vec<f64> = run.episodes.iter().filter_map(f).filter(|x| x.is_finite()).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let mode = run.mode.name();
    let mut rows = vec![
        Row::new(&format!("{key}.success"), &format!("{label}, {mode}: success ({n} episodes)"), run.success_rate())
            .unit("share")
            .higher_is_better(),
        Row::new(
            &format!("{key}.cube_error_m"),
            &format!("{label}, {mode}: median final cube error"),
            median(run.episodes.iter().map(|e| e.cube_error_m).collect()),
        )
        .unit("m"),
    ];
    if run.episodes.iter().any(|e| e.effector_step_error_m.is_some()) {
        rows.push(
            Row::new(
                &format!("{key}.effector_step_error_m"),
                &format!("{label}, {mode}: mean effector distance from the plan"),
                mean(|e| e.effector_step_error_m),
            )
            .unit("m"),
        );
    }
    for &(lo, hi) in bins {
        if let Some(s) = bin_success(run, lo, hi) {
            rows.push(
                Row::new(
                    &format!("{key}.len{lo}_{hi}.success"),
                    &format!("{label}, {mode}: success, T in {lo}-{hi}"),
                    s,
                )
                .unit("share")
                .higher_is_better(),
            );
        }
        if let Some(e) = bin_step_error(run, lo, hi) {
            rows.push(
                Row::new(
                    &format!("{key}.len{lo}_{hi}.effector_step_error_m"),
                    &format!("{label}, {mode}: effector step error, T in {lo}-{hi}"),
                    e,
                )
                .unit("m"),
            );
        }
    }
    rows
}

/// Table 5.5 (overall loss, three ways) and Table 5.6 (per head) of each variant.
fn tm_rows(v: &TmRun) -> Vec<Row> {
    let key = format!("tm.v{}", v.variant);
    let name = format!("TM #{} ({} {}x{})", v.variant, v.config.cell.name(), v.config.layers, v.config.units);
    let thesis = thesis_variant_loss(v.variant);
    let heads = v.test.padded.groups.len() as f64;
    let mut rows = vec![
        Row::new(&format!("{key}.loss"), &format!("{name}: test L_TM^(I), standardised targets"), v.test.loss()),
        Row {
            thesis,
            ..Row::new(
                &format!("{key}.loss_physical_mean"),
                &format!("{name}: test L_TM^(I), physical units, mean over heads (Eq. 4.11)"),
                v.test.loss_physical,
            )
            .unit("mixed")
        },
        Row {
            thesis,
            ..Row::new(
                &format!("{key}.loss_physical_sum"),
                &format!("{name}: test L_TM^(I), physical units, sum over heads (Keras's total)"),
                v.test.loss_physical * heads,
            )
            .unit("mixed")
        },
        Row::new(
            &format!("{key}.aided_loss"),
            &format!("{name}: test L_TM^(II) through the split FM and IM"),
            v.test_aided_loss,
        ),
        Row::new(
            &format!("{key}.train_s"),
            &format!("{name}: training wall time ({} epochs)", v.report.epoch_losses.len()),
            v.report.wall_s,
        )
        .unit("s"),
        Row::new(&format!("{key}.params"), &format!("{name}: parameters"), v.params as f64),
    ];
    rows.extend(head_rows(&v.test.padded, &key, &name, None));
    rows.extend(head_rows(&v.test.true_steps, &format!("{key}.true_steps"), &format!("{name} (true steps)"), None));
    rows
}

/// Our best variant per head beside the thesis's best per head (Table 5.6's bold figures).
fn best_head_rows(variants: &[TmRun]) -> Vec<Row> {
    let Some(first) = variants.first() else { return vec![] };
    first
        .test
        .padded
        .groups
        .iter()
        .enumerate()
        .map(|(h, g)| {
            let (best, v) = variants
                .iter()
                .map(|v| (v.test.padded.groups[h].mae, v.variant))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("at least one variant");
            let suffix = mae_suffix(&g.unit);
            Row::new(&format!("tm.best.{}.mae{suffix}", g.group), &format!("best TM {} MAE (#{v})", g.group), best)
                .unit(&g.unit)
                .thesis(&format!("{THESIS}.tm_best_head_mae.{}{suffix}", g.group))
        })
        .collect()
}

/// The report's rows, table by table (each also in `metrics.json`).
pub(super) struct Tables {
    /// Table 5.4 and the IM, with the baselines.
    pub(super) model: Vec<Row>,
    /// The FM and IM of the trajectory models' training split.
    pub(super) split: Vec<Row>,
    /// Every variant's losses and heads (Table 5.5).
    pub(super) tm: Vec<Row>,
    /// Our best variant per head (Table 5.6).
    pub(super) best_heads: Vec<Row>,
    /// The executed plans, the command model and the policy.
    pub(super) plan: Vec<Row>,
    /// The padding tail.
    pub(super) padding: Vec<Row>,
    /// L_TM^(I) against L_TM^(II).
    pub(super) aided: Vec<Row>,
}

impl Tables {
    pub(super) fn of(data: &Transitions, results: &Results) -> Result<Tables> {
        let (tm, plans) = (&results.tm, &results.plans);
        let mut model = fm_im_rows(&results.fm.cv, &results.im.cv, &data.layout, THESIS)?;
        model.extend(no_change_rows(data));
        model.extend(zero_action_rows(data));

        let split = &results.split;
        let mut split_rows = head_rows(&split.fm, "split.fm", "split FM", None);
        for (head, key, unit) in [(JOINTS, "joints.mae_rad", "rad"), (MAGNET, "magnet.mae", "1")] {
            split_rows.push(
                Row::new(&format!("split.im.{key}"), &format!("split IM {head} MAE"), split.im.try_mae(head)?)
                    .unit(unit),
            );
        }

        let tm_table: Vec<Row> = tm.variants.iter().flat_map(tm_rows).collect();
        let best_heads = best_head_rows(&tm.variants);

        let bins = length_bins(&plans.runs);
        let mut plan_table = Vec::new();
        for r in &plans.runs {
            plan_table.extend(plan_rows(
                r,
                &planner_label(&r.planner, &tm.variants.iter().chain(&tm.aided).cloned().collect::<Vec<_>>()),
                &bins,
            ));
        }
        for r in &plans.runs {
            plan_table.push(
                Row::new(
                    &format!("plan.{}.{}.plan_ms_per_step", r.planner.name(), r.mode.name()),
                    &format!("{}, {}: planning time per executed step", r.planner.name(), r.mode.name()),
                    r.plan_ms_per_step(),
                )
                .unit("ms"),
            );
        }
        let fit = &results.command_fit;
        plan_table.extend([
            Row::new("command.mae_rad", "servo-command model: MAE of the command offset (training steps)", fit.mae_rad)
                .unit("rad"),
            Row::new(
                "command.delta_mae_rad",
                "targets at theta + a: MAE of the command offset (training steps)",
                fit.delta_mae_rad,
            )
            .unit("rad"),
            Row::new(
                "policy.train_wall_s",
                "goal-conditioned policy: training time, every DAgger round and its rollouts included",
                results.policy.total_wall_s(),
            )
            .unit("s"),
        ]);
        for (k, r) in results.policy.rounds.iter().enumerate() {
            plan_table.push(
                Row::new(
                    &format!("policy.dagger{}.train_success", k + 1),
                    &format!("DAgger round {}: the policy rolled out on the training goals, placed", k + 1),
                    r.successes as f64 / r.rollouts.max(1) as f64,
                )
                .unit("")
                .higher_is_better(),
            );
        }
        if let Some(s) = plans.routine_success {
            plan_table.push(
                Row::new("plan.routine.success", "the scripted routine's own placements (all episodes)", s)
                    .unit("share")
                    .higher_is_better(),
            );
        }
        let mut padding_rows = vec![
            Row::new(
                "padding.data_joint_norm_rad",
                "recorded joint actions: mean ||a|| per step (test episodes)",
                plans.data_joint_norm,
            )
            .unit("rad"),
        ];
        for p in &plans.padding {
            let key = format!("padding.{}", p.tm);
            padding_rows.extend([
                Row::new(
                    &format!("{key}.tail_norm"),
                    &format!("TM {}: IM's mean ||a|| on the padded tail ({} episodes)", p.tm, p.episodes),
                    p.tail_norm,
                )
                .unit("mixed"),
                Row::new(
                    &format!("{key}.tail_joint_norm_rad"),
                    &format!("TM {}: IM's mean ||a_joints|| on the padded tail", p.tm),
                    p.tail_joint_norm,
                )
                .unit("rad"),
                Row::new(
                    &format!("{key}.tail_max_norm"),
                    &format!("TM {}: largest ||a|| on a padded step", p.tm),
                    p.tail_max_norm,
                )
                .unit("mixed"),
                Row::new(
                    &format!("{key}.true_joint_norm_rad"),
                    &format!("TM {}: IM's mean ||a_joints|| on the true steps", p.tm),
                    p.true_joint_norm,
                )
                .unit("rad"),
            ]);
        }

        let aided_rows: Vec<Row> = tm.aided.iter().flat_map(|r| aided_rows(r, results)).collect();
        Ok(Tables {
            model,
            split: split_rows,
            tm: tm_table,
            best_heads,
            plan: plan_table,
            padding: padding_rows,
            aided: aided_rows,
        })
    }

    pub(super) fn all(&self) -> Vec<Row> {
        [&self.model, &self.split, &self.tm, &self.best_heads, &self.plan, &self.padding, &self.aided]
            .into_iter()
            .flatten()
            .cloned()
            .collect()
    }
}

/// One model of the aided study: test losses, effector MAE, executed success, cost per epoch.
fn aided_rows(r: &TmRun, results: &Results) -> Vec<Row> {
    let tag = match r.loss {
        TmLoss::Elementwise => "elementwise",
        TmLoss::Aided => "aided",
    };
    let key = format!("aided.{tag}.n{}", r.train_episodes);
    let name = format!("{}, {} episodes", r.loss.label(), r.train_episodes);
    let epochs = r.report.epoch_losses.len().max(1) as f64;
    let mut rows = vec![
        Row::new(&format!("{key}.loss"), &format!("{name}: test L_TM^(I), standardised"), r.test.loss()),
        Row::new(
            &format!("{key}.loss_physical_mean"),
            &format!("{name}: test L_TM^(I), physical units, mean over heads"),
            r.test.loss_physical,
        )
        .unit("mixed"),
        Row::new(&format!("{key}.aided_loss"), &format!("{name}: test L_TM^(II)"), r.test_aided_loss),
        Row::new(&format!("{key}.epoch_s"), &format!("{name}: training wall time per epoch"), r.report.wall_s / epochs)
            .unit("s"),
    ];
    for g in r.test.padded.groups.iter().filter(|g| g.group == causarm_layout::groups::EFFECTOR_POSITION) {
        rows.push(
            Row::new(&format!("{key}.effector_position.mae_m"), &format!("{name}: test effector MAE"), g.mae).unit("m"),
        );
    }
    if let Some(run) = run_of(results, &PlannerKind::Tm(r.name.clone()), RunMode::Closed) {
        rows.push(
            Row::new(&format!("{key}.success"), &format!("{name}: executed success, closed loop"), run.success_rate())
                .unit("share")
                .higher_is_better(),
        );
    }
    rows
}
