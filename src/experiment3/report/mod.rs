//! Experiment 3's report: Table 5.4 and the IM beside the thesis with no-change baselines; Tables
//! 5.5 and 5.6; the plans executed in the simulator (success per planner and mode, by trajectory
//! length, the padding tail); L_TM^(I) against L_TM^(II); the figures.

mod robot;

use super::Exp3Config;
use super::analysis::{best_variant, bin_step_error, bin_success, in_bin, length_bins, median, run_of};
use super::planning::{PlanRun, PlannerKind, RunMode};
use super::stages::Results;
use super::tm::{TmLoss, TmRun};
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{
    Markdown, Row, THESIS_RESULTS, fm_im_rows, format_value, mae_suffix, metrics_json, no_change_rows, run_facts,
    zero_action_rows,
};
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::Metrics;
use robot::{ANCHORS, planner_label, policy_paragraph, robot_grid};

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_3]`).
const THESIS: &str = "experiment_3";

/// Table 5.5's overall L_TM^(I) of variant `id` (`tm_variants` in the reference file).
fn thesis_variant_loss(id: usize) -> Option<f64> {
    let table: toml::Table = THESIS_RESULTS.parse().ok()?;
    let variants = table.get(THESIS)?.get("tm_variants")?.as_array()?;
    let v = variants.iter().find(|v| v.get("id").and_then(|i| i.as_integer()) == Some(id as i64))?;
    v.get("loss")?.as_float()
}

/// A figure where higher is better (success rates).
fn higher(row: Row) -> Row {
    Row { lower_is_better: false, ..row }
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
            Row::new(&key, &format!("{label} {} MAE", g.group), g.mae, None, thesis.as_deref(), &g.unit)
        })
        .collect()
}

/// The rows of one executed run: success, median final cube error, mean step errors, and by
/// length.
fn plan_rows(run: &PlanRun, label: &str, bins: &[(usize, usize)]) -> Vec<Row> {
    let key = format!("plan.{}.{}", run.planner.name(), run.mode.name());
    let n = run.episodes.len();
    let mean = |f: fn(&super::planning::EpisodeRun) -> Option<f64>| {
        let v: Vec<f64> = run.episodes.iter().filter_map(f).filter(|x| x.is_finite()).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let mode = run.mode.name();
    let mut rows = vec![
        higher(Row::new(
            &format!("{key}.success"),
            &format!("{label}, {mode}: success ({n} episodes)"),
            run.success_rate(),
            None,
            None,
            "share",
        )),
        Row::new(
            &format!("{key}.cube_error_m"),
            &format!("{label}, {mode}: median final cube error"),
            median(run.episodes.iter().map(|e| e.cube_error_m).collect()),
            None,
            None,
            "m",
        ),
    ];
    if run.episodes.iter().any(|e| e.effector_step_error_m.is_some()) {
        rows.push(Row::new(
            &format!("{key}.effector_step_error_m"),
            &format!("{label}, {mode}: mean effector distance from the plan"),
            mean(|e| e.effector_step_error_m),
            None,
            None,
            "m",
        ));
    }
    for &(lo, hi) in bins {
        if let Some(s) = bin_success(run, lo, hi) {
            rows.push(higher(Row::new(
                &format!("{key}.len{lo}_{hi}.success"),
                &format!("{label}, {mode}: success, T in {lo}-{hi}"),
                s,
                None,
                None,
                "share",
            )));
        }
        if let Some(e) = bin_step_error(run, lo, hi) {
            rows.push(Row::new(
                &format!("{key}.len{lo}_{hi}.effector_step_error_m"),
                &format!("{label}, {mode}: effector step error, T in {lo}-{hi}"),
                e,
                None,
                None,
                "m",
            ));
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
        Row::new(
            &format!("{key}.loss"),
            &format!("{name}: test L_TM^(I), standardised targets"),
            v.test.loss(),
            None,
            None,
            "1",
        ),
        Row {
            thesis,
            ..Row::new(
                &format!("{key}.loss_physical_mean"),
                &format!("{name}: test L_TM^(I), physical units, mean over heads (Eq. 4.11)"),
                v.test.loss_physical,
                None,
                None,
                "mixed",
            )
        },
        Row {
            thesis,
            ..Row::new(
                &format!("{key}.loss_physical_sum"),
                &format!("{name}: test L_TM^(I), physical units, sum over heads (Keras's total)"),
                v.test.loss_physical * heads,
                None,
                None,
                "mixed",
            )
        },
        Row::new(
            &format!("{key}.aided_loss"),
            &format!("{name}: test L_TM^(II) through the split FM and IM"),
            v.test_aided_loss,
            None,
            None,
            "1",
        ),
        Row::new(
            &format!("{key}.train_s"),
            &format!("{name}: training wall time ({} epochs)", v.report.epoch_losses.len()),
            v.report.wall_s,
            None,
            None,
            "s",
        ),
        Row::new(&format!("{key}.params"), &format!("{name}: parameters"), v.params as f64, None, None, "1"),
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
            Row::new(
                &format!("tm.best.{}.mae{suffix}", g.group),
                &format!("best TM {} MAE (#{v})", g.group),
                best,
                None,
                Some(&format!("{THESIS}.tm_best_head_mae.{}{suffix}", g.group)),
                &g.unit,
            )
        })
        .collect()
}

/// Writes `metrics.json`, `report.md` and the figures of experiment 3.
pub(super) fn write(run: &RunDir, config: &Exp3Config, data: &Transitions, results: &Results) -> Result<()> {
    let m = &config.models;
    let (tm, plans) = (&results.tm, &results.plans);
    let figures = run.figures()?;
    let mut model = fm_im_rows(&results.fm.cv, &results.im.cv, &data.layout, THESIS)?;
    model.extend(no_change_rows(data));
    model.extend(zero_action_rows(data));

    let split = &results.split;
    let mut split_rows = head_rows(&split.fm, "split.fm", "split FM", None);
    for (head, key, unit) in [(JOINTS, "joints.mae_rad", "rad"), (MAGNET, "magnet.mae", "1")] {
        split_rows.push(Row::new(
            &format!("split.im.{key}"),
            &format!("split IM {head} MAE"),
            split.im.try_mae(head)?,
            None,
            None,
            unit,
        ));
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
        plan_table.push(Row::new(
            &format!("plan.{}.{}.plan_ms_per_step", r.planner.name(), r.mode.name()),
            &format!("{}, {}: planning time per executed step", r.planner.name(), r.mode.name()),
            r.plan_ms_per_step(),
            None,
            None,
            "ms",
        ));
    }
    let fit = &results.command_fit;
    plan_table.extend([
        Row::new(
            "command.mae_rad",
            "servo-command model: MAE of the command offset (training steps)",
            fit.mae_rad,
            None,
            None,
            "rad",
        ),
        Row::new(
            "command.delta_mae_rad",
            "targets at theta + a: MAE of the command offset (training steps)",
            fit.delta_mae_rad,
            None,
            None,
            "rad",
        ),
        Row::new(
            "policy.train_wall_s",
            "goal-conditioned policy: training time, every DAgger round and its rollouts included",
            results.policy.total_wall_s(),
            None,
            None,
            "s",
        ),
    ]);
    for (k, r) in results.policy.rounds.iter().enumerate() {
        plan_table.push(higher(Row::new(
            &format!("policy.dagger{}.train_success", k + 1),
            &format!("DAgger round {}: the policy rolled out on the training goals, placed", k + 1),
            r.successes as f64 / r.rollouts.max(1) as f64,
            None,
            None,
            "",
        )));
    }
    if let Some(s) = plans.routine_success {
        plan_table.push(higher(Row::new(
            "plan.routine.success",
            "the scripted routine's own placements (all episodes)",
            s,
            None,
            None,
            "share",
        )));
    }
    let mut padding_rows = vec![Row::new(
        "padding.data_joint_norm_rad",
        "recorded joint actions: mean ||a|| per step (test episodes)",
        plans.data_joint_norm,
        None,
        None,
        "rad",
    )];
    for p in &plans.padding {
        let key = format!("padding.{}", p.tm);
        padding_rows.extend([
            Row::new(
                &format!("{key}.tail_norm"),
                &format!("TM {}: IM's mean ||a|| on the padded tail ({} episodes)", p.tm, p.episodes),
                p.tail_norm,
                None,
                None,
                "mixed",
            ),
            Row::new(
                &format!("{key}.tail_joint_norm_rad"),
                &format!("TM {}: IM's mean ||a_joints|| on the padded tail", p.tm),
                p.tail_joint_norm,
                None,
                None,
                "rad",
            ),
            Row::new(
                &format!("{key}.tail_max_norm"),
                &format!("TM {}: largest ||a|| on a padded step", p.tm),
                p.tail_max_norm,
                None,
                None,
                "mixed",
            ),
            Row::new(
                &format!("{key}.true_joint_norm_rad"),
                &format!("TM {}: IM's mean ||a_joints|| on the true steps", p.tm),
                p.true_joint_norm,
                None,
                None,
                "rad",
            ),
        ]);
    }

    let aided_rows: Vec<Row> = tm.aided.iter().flat_map(|r| aided_rows(r, results)).collect();

    // Figures.
    super::figures::tm_curves(&figures, &tm.variants)?;
    super::figures::aided_curves(&figures, &tm.aided)?;
    let best = best_variant(results);
    let mut path_figures = Vec::new();
    if let Some(b) = best {
        let planner = PlannerKind::Tm(b.name.clone());
        let mut series: Vec<(String, &PlanRun)> = Vec::new();
        for mode in [RunMode::Open, RunMode::Closed, RunMode::Replan] {
            if let Some(r) = run_of(results, &planner, mode) {
                series.push((format!("TM #{}, {}", b.variant, mode.name()), r));
            }
        }
        if let Some(r) = run_of(results, &PlannerKind::Recorded, RunMode::Closed) {
            series.push(("recorded states, IM, closed".into(), r));
        }
        let named: Vec<(&str, &PlanRun)> = series.iter().map(|(n, r)| (n.as_str(), *r)).collect();
        super::figures::by_length(&figures, &named, &bins)?;
        if let Some(r) = run_of(results, &planner, RunMode::Closed) {
            path_figures = super::figures::paths(&figures, &r.paths)?;
        }
    }

    // metrics.json
    let (mut facts, mut run_info) = run_facts(run, &crate::ExperimentConfig::Three(config.clone()))?;
    let extra = serde_json::json!({
        "transitions": data.len(), "fm_epochs": m.fm_train.epochs, "im_epochs": m.im_train.epochs,
        "tm_epochs": m.tm.train.epochs, "aided_epochs": m.aided.train.epochs, "tm_steps": m.tm.steps,
        "tm_train_episodes": tm.train_episodes, "tm_test_episodes": tm.test_episodes,
        "tm_too_long_episodes": tm.too_long.len(), "executed_episodes": plans.executed.len(),
        "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s, "tm_wall_s": tm.wall_s,
        "plan_wall_s": plans.wall_s, "best_variant": best.map(|b| b.variant),
    });
    run_info.extend(extra.as_object().into_iter().flatten().map(|(k, v)| (k.clone(), v.clone())));
    let all: Vec<Row> = [&model, &split_rows, &tm_table, &best_heads, &plan_table, &padding_rows, &aided_rows]
        .into_iter()
        .flatten()
        .cloned()
        .collect();
    write_atomic(&run.join("metrics.json"), metrics_json(&all, serde_json::Value::Object(run_info)))?;

    // report.md
    let mut md = Markdown::new("Experiment 3: planning (KUKA iiwa, magnet, two cubes, pick-and-place)");
    let lengths: Vec<usize> = tm.test_lengths.iter().map(|l| l.1).collect();
    facts.extend([
        ("data", format!("{} transitions from {} pick-and-place episodes (thesis: 12,000 episodes of 13 to 30 steps); test episodes of {} to {} steps", data.len(), config.datagen.episodes, lengths.iter().min().unwrap_or(&0), lengths.iter().max().unwrap_or(&0))),
        ("validation", format!("FM and IM: {}-fold cross-validation by episode; trajectory models: the first {} episodes by id train, the last {} test ({} episodes longer than L = {} left out)", m.folds, tm.train_episodes, tm.test_episodes, tm.too_long.len(), m.tm.steps)),
        ("FM", format!("trunk {:?}, heads {:?}, {:?}; {} epochs ({:.0} s for all folds and the all-data FM)", m.fm.trunk, m.fm.head, m.fm.activation, m.fm_train.epochs, results.fm.wall_s)),
        ("IM", format!("monolithic, hidden {:?}, {} epochs of {:?} ({:.0} s)", m.im.hidden, m.im_train.epochs, m.im_train.optimizer.kind, results.im.wall_s)),
        ("trajectory models", format!("variants {:?} of Table 5.5; [s(0), s(T)] repeated at each of L = {} steps, heads {:?}, predicting s(t) - s(0): {}; {} epochs of {:?} {:.0e}, batch {} ({:.0} s for the stage)", m.tm.variants, m.tm.steps, m.tm.head, m.tm.predict_delta, m.tm.train.epochs, m.tm.train.optimizer.kind, m.tm.train.optimizer.learning_rate, m.tm.train.batch_size, tm.wall_s)),
        ("plans", format!("{} test episodes executed per planner and mode ({:.0} s); budget L = {} steps, then {} settle steps; success: the moved cube within {} m of its goal, the magnet released, a stack standing; closed loop replans every {} steps in its third mode; action to command: {:?}", plans.executed.len(), plans.wall_s, m.tm.steps, config.routine.settle_steps, config.routine.tolerance_m, m.plan.replan_every, m.plan.mapping)),
    ]);
    md.facts(&facts);
    md.section("Forward and inverse models (Table 5.4; MAE, mean ± sd over folds)")
        .paragraph(
            "Rotation errors are on wrapped differences. The baselines, over all transitions: the FM's predicts \
             s(t+1) = s(t), the IM's a(t) = 0.",
        )
        .rows(&model);
    md.section("The FM and IM the planner and L_TM^(II) use")
        .paragraph(&format!("Trained on the {} transitions of the trajectory models' training episodes with the settings above, tested on the {} of their test episodes, so that no executed episode was seen by any model.", split.train_transitions, split.test_transitions))
        .rows(&split_rows);
    md.section("Trajectory models (Tables 5.5 and 5.6)")
        .paragraph("Our L_TM^(I) three ways, on the test episodes' padded steps 1..L: (1) what we train on, the mean over heads of each head's MSE of standardised targets (each column's change from s(0), divided by its standard deviation over the training episodes' padded steps); (2) Eq. 4.11 with Eq. 4.2 in physical units (m, rad wrapped, the magnet's 0/1), the mean over the eight heads; (3) the sum over the heads, which is the total loss Keras reports for a model of several outputs (the thesis's code was Keras, with no normalisation of states). The thesis's Table 5.5 figure is set beside (2) and (3): which of the two it is, the thesis does not say. Per-head MAE is over the padded steps, as the loss; `(true steps)` rows leave the padded tail out.")
        .grid(&["variant", "cell", "n_r", "d_r", "parameters", "test L (standardised)", "test L (physical, mean)", "test L (physical, sum)", "thesis", "training s"], &tm.variants.iter().map(|v| vec![
            format!("#{}", v.variant), v.config.cell.name().into(), v.config.layers.to_string(), v.config.units.to_string(), v.params.to_string(),
            format_value(v.test.loss()), format_value(v.test.loss_physical), format_value(v.test.loss_physical * v.test.padded.groups.len() as f64),
            thesis_variant_loss(v.variant).map_or("—".into(), format_value), format!("{:.0}", v.report.wall_s),
        ]).collect::<Vec<_>>());
    let mut header = vec!["head (MAE)".to_owned()];
    header.extend(tm.variants.iter().map(|v| format!("#{}", v.variant)));
    let head_names: Vec<String> = tm
        .variants
        .first()
        .map(|v| v.test.padded.groups.iter().map(|g| format!("{} [{}]", g.group, g.unit)).collect())
        .unwrap_or_default();
    let head_grid: Vec<Vec<String>> = head_names
        .iter()
        .enumerate()
        .map(|(h, name)| {
            std::iter::once(name.clone())
                .chain(tm.variants.iter().map(|v| format_value(v.test.padded.groups[h].mae)))
                .collect()
        })
        .collect();
    md.grid(&header.iter().map(String::as_str).collect::<Vec<_>>(), &head_grid)
        .paragraph("Our best variant per head beside the thesis's best per head (its bold figures in Table 5.6):")
        .rows(&best_heads)
        .figure("training curves", "figures/tm_loss_curves.png")
        .paragraph("The curves are the training loss per epoch; the models API records no test loss per epoch, so each legend gives the variant's final test loss instead.");
    let grid_row = |p: &PlannerKind, cell: &dyn Fn(&PlanRun) -> String| -> Vec<String> {
        let mut row = vec![planner_label(p, &tm.variants)];
        for mode in [RunMode::Open, RunMode::Closed, RunMode::Replan] {
            row.push(run_of(results, p, mode).map_or("—".into(), cell));
        }
        row
    };
    let mut planners: Vec<PlannerKind> = tm.variants.iter().map(|v| PlannerKind::Tm(v.name.clone())).collect();
    planners.extend([
        PlannerKind::RecordedOracleTrack,
        PlannerKind::RecordedOracle,
        PlannerKind::Recorded,
        PlannerKind::Policy,
        PlannerKind::PolicyFresh,
        PlannerKind::StraightLine,
        PlannerKind::OneStep,
    ]);
    let routine = plans.routine_success.map_or("not recorded".into(), |s| format!("{s:.2}"));
    md.section("Planning as a robot runs it (beyond the thesis)")
        .paragraph(&format!(
            "Every row but the first runs without looking ahead in the simulator: the `learned` mapping turns a wanted joint change into servo targets by a linear model of the servos fitted on the training episodes' commands (from the wanted change, the last achieved change and the last command; its offset MAE {} rad against {} rad for targets at theta + a). `track_6` tries each step on a snapshot of the true simulator: the upper bound. Success on held-out episodes of the split, closed loop unless the column says open.",
            format_value(fit.mae_rad), format_value(fit.delta_mae_rad)
        ))
        .paragraph(&policy_paragraph(results, config))
        .grid(&["planner", "mapping", "open loop (n)", "closed loop (n)", "planning ms / step", "training s"], &robot_grid(results))
        .paragraph("For scale, the published figures of the methods robot-learning users compare against, each on its own benchmark and data (ours: the quick data's transitions above); they are anchors, not the same task:")
        .grid(&["method", "task", "success", "source"], &ANCHORS.iter().map(|a| vec![a.0.into(), a.1.into(), a.2.into(), a.3.into()]).collect::<Vec<_>>());
    md.section("Plans executed in the simulator (beyond the thesis)")
        .paragraph(&format!("Each of {} test episodes starts from its own seed's scene (its recorded s(0)) toward its recorded goal s(T). The IM of the training split turns the plan into actions (Eq. 4.9); open loop computes them all from the plan, closed loop each from the observed state and the next planned state, and the third mode replans from the observed state every {} steps (the trajectory model was trained from episode starts only, so a replan asks it from states it never started from). A trajectory model's plan has all L = {} steps: the planner is not told T. The scripted routine's own placement success over the run: {routine}.", plans.executed.len(), m.plan.replan_every, m.tm.steps))
        .paragraph("Success rate per planner and mode, then the median distance of the moved cube from its goal at the end (m) and the mean distance of the effector from the planned state aimed at in each step (m); `metrics.json` has every figure (`plan.<planner>.<mode>.*`).")
        .grid(&["planner", "open loop", "closed loop", &format!("closed, replan every {}", m.plan.replan_every)], &planners.iter().map(|p| grid_row(p, &|r| format!("{:.2}", r.success_rate()))).collect::<Vec<_>>())
        .grid(&["planner: cube error / effector step error", "open loop", "closed loop", "replanning"], &planners.iter().map(|p| grid_row(p, &|r| {
            let mean_step = r.episodes.iter().filter_map(|e| e.effector_step_error_m).filter(|x| x.is_finite()).sum::<f64>() / r.episodes.len().max(1) as f64;
            format!("{} / {}", format_value(median(r.episodes.iter().map(|e| e.cube_error_m).collect())), format_value(mean_step))
        })).collect::<Vec<_>>());
    if let Some(b) = best {
        let mut rows = Vec::new();
        for &(lo, hi) in &bins {
            let mut row = vec![format!("{lo}-{hi}")];
            let n = run_of(results, &PlannerKind::Tm(b.name.clone()), RunMode::Closed)
                .map_or(0, |r| in_bin(r, lo, hi).count());
            row.push(n.to_string());
            for (p, mode) in [
                (PlannerKind::Tm(b.name.clone()), RunMode::Open),
                (PlannerKind::Tm(b.name.clone()), RunMode::Closed),
                (PlannerKind::Tm(b.name.clone()), RunMode::Replan),
                (PlannerKind::Recorded, RunMode::Closed),
            ] {
                let r = run_of(results, &p, mode);
                row.push(r.and_then(|r| bin_success(r, lo, hi)).map_or("—".into(), |s| format!("{s:.2}")));
                row.push(r.and_then(|r| bin_step_error(r, lo, hi)).map_or("—".into(), format_value));
            }
            rows.push(row);
        }
        md.section("Error against trajectory length (the thesis's open question)")
            .paragraph(&format!("TM #{} (the variant with the best closed-loop success, ties to the lower test loss) and the recorded states with the IM, by the episode's recorded length T; success rate and the mean per-step distance of the effector from the planned state aimed at (m). Every run's figures by length are in `metrics.json` (`plan.<planner>.<mode>.len<lo>_<hi>.*`).", b.variant))
            .grid(&["T", "episodes", "open: success", "open: step error", "closed: success", "closed: step error", "replan: success", "replan: step error", "recorded + IM: success", "recorded + IM: step error"], &rows)
            .figure("success and step error against trajectory length", "figures/success_by_length.png");
    }
    md.section("The padding tail (Eq. 4.10)")
        .paragraph("On the padded tail (steps T..L of a plan, where the training trajectories repeat s(T)) an optimal model's actions are ~0. Measured on every test episode's plan: the norm of the IM's action on each padded step (joint changes in rad and a_mgt together, and the joint changes alone), beside the IM's joint actions on the true steps and the recorded joint actions.")
        .rows(&padding_rows);
    md.section("L_TM^(I) against the FM/IM-aided L_TM^(II) (Alg. 4.2, Eq. 4.12)")
        .paragraph(&format!("Variant #{} trained on the first {:?} of the training episodes, each on both losses ({} epochs, the same seed; L_TM^(II)'s first epoch is L_TM^(I)), through the FM and IM of the training split (trained on all of it: the thesis's premise is a TM that needs fewer demonstrations than the models of the world). L_TM^(II) follows Alg. 4.2 exactly: the rectified trajectory through the frozen FM and IM over all L steps, gradients flowing through them into the TM; its L_FM terms are on the same standardised scale as L_TM^(I). Executed success is closed loop on the same test episodes as above. The standardised losses use each model's own training statistics (a smaller share has other standard deviations, some near the floor), so across shares compare the physical L_TM^(I) and the effector MAE. Training cost per epoch is the training wall time over the epochs, with the jobs two at a time on the machine's two cores.", m.aided.variant, m.aided.fractions, m.aided.train.epochs))
        .rows(&aided_rows);
    md.figure("aided training curves", "figures/aided_loss_curves.png");
    if let (Some(b), false) = (best, path_figures.is_empty()) {
        md.section("Planned and executed paths").paragraph(&format!(
            "TM #{}, closed loop, the first executed test episodes: the effector and the moved cube, planned against \
             executed, from above and from the side, with the cube's goal.",
            b.variant
        ));
        for stem in &path_figures {
            md.figure(stem, &format!("figures/{stem}.png"));
        }
    }
    // The clips of the run (src/render.rs), when it has any.
    crate::render::add_clips(&mut md, run)?;
    write_atomic(&run.join("report.md"), md.finish())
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
        Row::new(
            &format!("{key}.loss"),
            &format!("{name}: test L_TM^(I), standardised"),
            r.test.loss(),
            None,
            None,
            "1",
        ),
        Row::new(
            &format!("{key}.loss_physical_mean"),
            &format!("{name}: test L_TM^(I), physical units, mean over heads"),
            r.test.loss_physical,
            None,
            None,
            "mixed",
        ),
        Row::new(&format!("{key}.aided_loss"), &format!("{name}: test L_TM^(II)"), r.test_aided_loss, None, None, "1"),
        Row::new(
            &format!("{key}.epoch_s"),
            &format!("{name}: training wall time per epoch"),
            r.report.wall_s / epochs,
            None,
            None,
            "s",
        ),
    ];
    for g in r.test.padded.groups.iter().filter(|g| g.group == causarm_layout::groups::EFFECTOR_POSITION) {
        rows.push(Row::new(
            &format!("{key}.effector_position.mae_m"),
            &format!("{name}: test effector MAE"),
            g.mae,
            None,
            None,
            "m",
        ));
    }
    if let Some(run) = run_of(results, &PlannerKind::Tm(r.name.clone()), RunMode::Closed) {
        rows.push(higher(Row::new(
            &format!("{key}.success"),
            &format!("{name}: executed success, closed loop"),
            run.success_rate(),
            None,
            None,
            "share",
        )));
    }
    rows
}
