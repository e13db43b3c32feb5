//! Experiment 3's report: Table 5.4 and the IM beside the thesis with no-change baselines; Tables
//! 5.5 and 5.6; the plans executed in the simulator (success per planner and mode, by trajectory
//! length, the padding tail); L_TM^(I) against L_TM^(II); the figures.

mod robot;
mod rows;

use super::Exp3Config;
use super::analysis::{best_variant, bin_step_error, bin_success, in_bin, length_bins, median, run_of};
use super::planning::{PlanRun, PlannerKind, RunMode};
use super::stages::Results;
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{Facts, Markdown, fm_im_facts, format_value, metrics_json, run_facts};
use crate::thesis::Thesis;
use anyhow::Result;
use causarm_dataset::Transitions;
use robot::{ANCHORS, planner_label, policy_paragraph, robot_grid};
use rows::{Tables, thesis_variant_loss};

/// Writes `metrics.json`, `report.md` and the figures of experiment 3.
pub(super) fn write(run: &RunDir, config: &Exp3Config, data: &Transitions, results: &Results) -> Result<()> {
    let t = Tables::of(data, results)?;
    let path_figures = draw_figures(run, results)?;
    let (mut facts, run_info) = run_facts(run, &crate::ExperimentConfig::Three(config.clone()))?;
    write_metrics(run, config, data, results, &t, run_info)?;
    facts.extend(settings(config, data, results));
    let mut md = Markdown::new("Experiment 3: planning (KUKA iiwa, magnet, two cubes, pick-and-place)");
    md.facts(&facts);
    models_section(&mut md, &t);
    split_section(&mut md, results, &t);
    tm_section(&mut md, results, &t);
    robot_section(&mut md, config, results);
    executed_section(&mut md, config, results);
    length_section(&mut md, results);
    padding_section(&mut md, &t);
    aided_section(&mut md, config, &t);
    paths_section(&mut md, results, &path_figures);
    // The clips of the run (src/render.rs), when it has any.
    crate::render::add_clips(&mut md, run)?;
    write_atomic(&run.join("report.md"), md.finish())
}

/// The figures: training curves, success by length, the best variant's paths (their stems).
fn draw_figures(run: &RunDir, results: &Results) -> Result<Vec<String>> {
    let figures = run.figures()?;
    let (tm, plans) = (&results.tm, &results.plans);
    let bins = length_bins(&plans.runs);
    let best = best_variant(results);
    super::figures::tm_curves(&figures, &tm.variants)?;
    super::figures::aided_curves(&figures, &tm.aided)?;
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
    Ok(path_figures)
}

/// `metrics.json`: every row, and the run's settings and stage times under `run`.
fn write_metrics(
    run: &RunDir,
    config: &Exp3Config,
    data: &Transitions,
    results: &Results,
    t: &Tables,
    mut run_info: serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    let m = &config.models;
    let (tm, plans) = (&results.tm, &results.plans);
    let best = best_variant(results);
    let extra = serde_json::json!({
        "transitions": data.len(), "fm_epochs": m.fm_train.epochs, "im_epochs": m.im_train.epochs,
        "tm_epochs": m.tm.train.epochs, "aided_epochs": m.aided.train.epochs, "tm_steps": m.tm.steps,
        "tm_train_episodes": tm.train_episodes, "tm_test_episodes": tm.test_episodes,
        "tm_too_long_episodes": tm.too_long.len(), "executed_episodes": plans.executed.len(),
        "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s, "tm_wall_s": tm.wall_s,
        "plan_wall_s": plans.wall_s, "best_variant": best.map(|b| b.variant),
    });
    run_info.extend(extra.as_object().into_iter().flatten().map(|(k, v)| (k.clone(), v.clone())));
    write_atomic(&run.join("metrics.json"), metrics_json(&t.all(), serde_json::Value::Object(run_info)))
}

/// The settings table's experiment-3 facts: data, validation, models, plans.
fn settings(config: &Exp3Config, data: &Transitions, results: &Results) -> Facts {
    let m = &config.models;
    let (tm, plans) = (&results.tm, &results.plans);
    let lengths: Vec<usize> = tm.test_lengths.iter().map(|l| l.1).collect();
    let [fm_fact, im_fact] =
        fm_im_facts((&m.fm, &m.fm_train), (&m.im, &m.im_train), results.fm.wall_s, results.im.wall_s);
    vec![
        (
            "data",
            format!(
                "{} transitions from {} pick-and-place episodes (thesis: {} episodes of {} to {} \
                     steps); test episodes of {} to {} steps",
                data.len(),
                config.datagen.episodes,
                Thesis::get().experiment_3.episodes,
                Thesis::get().experiment_3.steps_per_episode_min,
                Thesis::get().experiment_3.steps_per_episode_max,
                lengths.iter().min().unwrap_or(&0),
                lengths.iter().max().unwrap_or(&0)
            ),
        ),
        (
            "validation",
            format!(
                "FM and IM: {}-fold cross-validation by episode; trajectory models: the first {} \
                     episodes by id train, the last {} test ({} episodes longer than L = {} left out)",
                m.folds,
                tm.train_episodes,
                tm.test_episodes,
                tm.too_long.len(),
                m.tm.steps
            ),
        ),
        fm_fact,
        im_fact,
        (
            "trajectory models",
            format!(
                "variants {:?} of Table 5.5; [s(0), s(T)] repeated at each of L = {} steps, heads \
                     {:?}, predicting s(t) - s(0): {}; {} epochs of {:?} {:.0e}, batch {} ({:.0} s for the \
                     stage)",
                m.tm.variants,
                m.tm.steps,
                m.tm.head,
                m.tm.predict_delta,
                m.tm.train.epochs,
                m.tm.train.optimizer.kind,
                m.tm.train.optimizer.learning_rate,
                m.tm.train.batch_size,
                tm.wall_s
            ),
        ),
        (
            "plans",
            format!(
                "{} test episodes executed per planner and mode ({:.0} s); budget L = {} steps, then \
                     {} settle steps; success: the moved cube within {} m of its goal, the magnet \
                     released, a stack standing; closed loop replans every {} steps in its third mode; \
                     action to command: {:?}",
                plans.executed.len(),
                plans.wall_s,
                m.tm.steps,
                config.routine.settle_steps,
                config.routine.tolerance_m,
                m.plan.replan_every,
                m.plan.mapping
            ),
        ),
    ]
}

fn models_section(md: &mut Markdown, t: &Tables) {
    md.section("Forward and inverse models (Table 5.4; MAE, mean ± sd over folds)")
        .paragraph(
            "Rotation errors are on wrapped differences. The baselines, over all transitions: the FM's predicts \
             s(t+1) = s(t), the IM's a(t) = 0.",
        )
        .rows(&t.model);
}

fn split_section(md: &mut Markdown, results: &Results, t: &Tables) {
    let split = &results.split;
    md.section("The FM and IM the planner and L_TM^(II) use")
        .paragraph(&format!(
            "Trained on the {} transitions of the trajectory models' training episodes with the settings \
             above, tested on the {} of their test episodes, so that no executed episode was seen by any \
             model.",
            split.train_transitions, split.test_transitions
        ))
        .rows(&t.split);
}

fn tm_section(md: &mut Markdown, results: &Results, t: &Tables) {
    let tm = &results.tm;
    md.section("Trajectory models (Tables 5.5 and 5.6)")
        .paragraph(
            "Our L_TM^(I) three ways, on the test episodes' padded steps 1..L: (1) what we train on, the \
             mean over heads of each head's MSE of standardised targets (each column's change from s(0), \
             divided by its standard deviation over the training episodes' padded steps); (2) Eq. 4.11 \
             with Eq. 4.2 in physical units (m, rad wrapped, the magnet's 0/1), the mean over the eight \
             heads; (3) the sum over the heads, which is the total loss Keras reports for a model of \
             several outputs (the thesis's code was Keras, with no normalisation of states). The thesis's \
             Table 5.5 figure is set beside (2) and (3): which of the two it is, the thesis does not say. \
             Per-head MAE is over the padded steps, as the loss; `(true steps)` rows leave the padded tail \
             out.",
        )
        .grid(
            &[
                "variant",
                "cell",
                "n_r",
                "d_r",
                "parameters",
                "test L (standardised)",
                "test L (physical, mean)",
                "test L (physical, sum)",
                "thesis",
                "training s",
            ],
            &tm.variants
                .iter()
                .map(|v| {
                    vec![
                        format!("#{}", v.variant),
                        v.config.cell.name().into(),
                        v.config.layers.to_string(),
                        v.config.units.to_string(),
                        v.params.to_string(),
                        format_value(v.test.loss()),
                        format_value(v.test.loss_physical),
                        format_value(v.test.loss_physical * v.test.padded.groups.len() as f64),
                        thesis_variant_loss(v.variant).map_or("—".into(), format_value),
                        format!("{:.0}", v.report.wall_s),
                    ]
                })
                .collect::<Vec<_>>(),
        );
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
        .rows(&t.best_heads)
        .figure("training curves", "figures/tm_loss_curves.png");
    if tm.variants.iter().any(|v| !v.report.watched_losses.is_empty()) {
        md.figure("test loss per epoch", &format!("figures/{}.png", super::figures::TM_TEST_CURVES)).paragraph(
            "The first figure is each variant's training loss per epoch, the second its loss on the test split \
             after each epoch (watched, never trained on, never stopped on); each legend gives the final test loss.",
        );
    } else {
        md.paragraph(
            "The curves are the training loss per epoch; these records hold no test loss per epoch, so each \
             legend gives the variant's final test loss.",
        );
    }
}

/// The planners compared as a robot runs them, beside the anchors' published figures.
fn robot_section(md: &mut Markdown, config: &Exp3Config, results: &Results) {
    let fit = &results.command_fit;
    md.section("Planning as a robot runs it (beyond the thesis)")
        .paragraph(&format!(
            "Every row but the first runs without looking ahead in the simulator: the `learned` \
                 mapping turns a wanted joint change into servo targets by a linear model of the servos \
                 fitted on the training episodes' commands (from the wanted change, the last achieved \
                 change and the last command; its offset MAE {} rad against {} rad for targets at theta + \
                 a). `track_6` tries each step on a snapshot of the true simulator: the upper bound. \
                 Success on held-out episodes of the split, closed loop unless the column says open.",
            format_value(fit.mae_rad),
            format_value(fit.delta_mae_rad)
        ))
        .paragraph(&policy_paragraph(results, config))
        .grid(
            &["planner", "mapping", "open loop (n)", "closed loop (n)", "planning ms / step", "training s"],
            &robot_grid(results),
        )
        .paragraph(
            "For scale, the published figures of the methods robot-learning users compare against, each on \
             its own benchmark and data (ours: the quick data's transitions above); they are anchors, not \
             the same task:",
        )
        .grid(
            &["method", "task", "success", "source"],
            &ANCHORS.iter().map(|a| vec![a.0.into(), a.1.into(), a.2.into(), a.3.into()]).collect::<Vec<_>>(),
        );
}

/// Every planner and mode executed on the test episodes: success, cube and step errors.
fn executed_section(md: &mut Markdown, config: &Exp3Config, results: &Results) {
    let m = &config.models;
    let (tm, plans) = (&results.tm, &results.plans);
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
    md.section("Plans executed in the simulator (beyond the thesis)")
        .paragraph(&format!(
            "Each of {} test episodes starts from its own seed's scene (its recorded s(0)) toward its \
             recorded goal s(T). The IM of the training split turns the plan into actions (Eq. 4.9); open \
             loop computes them all from the plan, closed loop each from the observed state and the next \
             planned state, and the third mode replans from the observed state every {} steps (the \
             trajectory model was trained from episode starts only, so a replan asks it from states it \
             never started from). A trajectory model's plan has all L = {} steps: the planner is not told \
             T. The scripted routine's own placement success over the run: {routine}.",
            plans.executed.len(),
            m.plan.replan_every,
            m.tm.steps
        ))
        .paragraph(
            "Success rate per planner and mode, then the median distance of the moved cube from its goal \
             at the end (m) and the mean distance of the effector from the planned state aimed at in each \
             step (m); `metrics.json` has every figure (`plan.<planner>.<mode>.*`).",
        )
        .grid(
            &["planner", "open loop", "closed loop", &format!("closed, replan every {}", m.plan.replan_every)],
            &planners.iter().map(|p| grid_row(p, &|r| format!("{:.2}", r.success_rate()))).collect::<Vec<_>>(),
        )
        .grid(
            &["planner: cube error / effector step error", "open loop", "closed loop", "replanning"],
            &planners
                .iter()
                .map(|p| {
                    grid_row(p, &|r| {
                        let mean_step = r
                            .episodes
                            .iter()
                            .filter_map(|e| e.effector_step_error_m)
                            .filter(|x| x.is_finite())
                            .sum::<f64>()
                            / r.episodes.len().max(1) as f64;
                        format!(
                            "{} / {}",
                            format_value(median(r.episodes.iter().map(|e| e.cube_error_m).collect())),
                            format_value(mean_step)
                        )
                    })
                })
                .collect::<Vec<_>>(),
        );
}

/// The best variant's success and step error by the episode's recorded length.
fn length_section(md: &mut Markdown, results: &Results) {
    let bins = length_bins(&results.plans.runs);
    let best = best_variant(results);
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
            .paragraph(&format!(
                "TM #{} (the variant with the best closed-loop success, ties to the lower test loss) and \
                 the recorded states with the IM, by the episode's recorded length T; success rate and the \
                 mean per-step distance of the effector from the planned state aimed at (m). Every run's \
                 figures by length are in `metrics.json` (`plan.<planner>.<mode>.len<lo>_<hi>.*`).",
                b.variant
            ))
            .grid(
                &[
                    "T",
                    "episodes",
                    "open: success",
                    "open: step error",
                    "closed: success",
                    "closed: step error",
                    "replan: success",
                    "replan: step error",
                    "recorded + IM: success",
                    "recorded + IM: step error",
                ],
                &rows,
            )
            .figure("success and step error against trajectory length", "figures/success_by_length.png");
    }
}

fn padding_section(md: &mut Markdown, t: &Tables) {
    md.section("The padding tail (Eq. 4.10)")
        .paragraph(
            "On the padded tail (steps T..L of a plan, where the training trajectories repeat s(T)) an \
             optimal model's actions are ~0. Measured on every test episode's plan: the norm of the IM's \
             action on each padded step (joint changes in rad and a_mgt together, and the joint changes \
             alone), beside the IM's joint actions on the true steps and the recorded joint actions.",
        )
        .rows(&t.padding);
}

fn aided_section(md: &mut Markdown, config: &Exp3Config, t: &Tables) {
    let m = &config.models;
    md.section("L_TM^(I) against the FM/IM-aided L_TM^(II) (Alg. 4.2, Eq. 4.12)")
        .paragraph(&format!(
            "Variant #{} trained on the first {:?} of the training episodes, each on both losses ({} \
             epochs, the same seed; L_TM^(II)'s first epoch is L_TM^(I)), through the FM and IM of the \
             training split (trained on all of it: the thesis's premise is a TM that needs fewer \
             demonstrations than the models of the world). L_TM^(II) follows Alg. 4.2 exactly: the \
             rectified trajectory through the frozen FM and IM over all L steps, gradients flowing through \
             them into the TM; its L_FM terms are on the same standardised scale as L_TM^(I). Executed \
             success is closed loop on the same test episodes as above. The standardised losses use each \
             model's own training statistics (a smaller share has other standard deviations, some near the \
             floor), so across shares compare the physical L_TM^(I) and the effector MAE. Training cost \
             per epoch is the training wall time over the epochs.",
            m.aided.variant, m.aided.fractions, m.aided.train.epochs
        ))
        .rows(&t.aided);
    md.figure("aided training curves", "figures/aided_loss_curves.png");
}

fn paths_section(md: &mut Markdown, results: &Results, path_figures: &[String]) {
    let best = best_variant(results);
    if let (Some(b), false) = (best, path_figures.is_empty()) {
        md.section("Planned and executed paths").paragraph(&format!(
            "TM #{}, closed loop, the first executed test episodes: the effector and the moved cube, planned against \
             executed, from above and from the side, with the cube's goal.",
            b.variant
        ));
        for stem in path_figures {
            md.figure(stem, &format!("figures/{stem}.png"));
        }
    }
}
