//! Experiment 1's report: `metrics.json`, `report.md` and the mental-simulation figure.

use super::compare::{
    ActionSteps, Beside, Outcome, describe, distance_to_table_5_2, side_by_side, value, write_step_histograms,
};
use super::stages::{AssemblyColumn, Results};
use super::{DataVariant, Exp1Config};
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{Markdown, Row, format_value, metrics_json, no_change_rows, over_folds};
use crate::thesis::Thesis;
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS};
use causarm_layout::stats::mean_std;
use causarm_models::CvReport;
use causarm_plot::{LinePanel, Series, write_line_panels};

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_1]`).
const THESIS: &str = "experiment_1";

/// One cross-validated row: (metrics key, label, cross-validation, head, thesis key, unit).
type CvRow<'a> = (&'a str, &'a str, &'a CvReport, &'a str, Option<&'a str>, &'a str);

/// The table rows of Table 5.2 and the FM, in report order.
fn model_rows(results: &Results) -> Result<Vec<Row>> {
    let Results { fm, im, floor, .. } = results;
    let thesis = |k: &str| format!("{THESIS}.{k}");
    let cv_rows: [CvRow; 6] = [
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
        rows.push(Row::new(key, label, m).spread(s).unit(unit).thesis_opt(thesis_key.map(thesis).as_deref()));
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
        let row = Row::new(key, label, m).spread(s).unit("rad").thesis(&thesis(thesis_key));
        rows.push(if baseline { row.baseline() } else { row });
    }
    rows.push(
        Row::new(
            "im.floor.given_state.mae_rad",
            "floor: best linear-Gaussian a(t) from theta(t) alone",
            floor.given_state,
        )
        .unit("rad"),
    );
    rows.push(
        Row::new(
            "im.floor.given_state_and_effector.mae_rad",
            "floor: best linear-Gaussian a(t) from theta(t), ef(t+1) (note 2)",
            floor.given_state_and_effector,
        )
        .unit("rad"),
    );
    if let Some(d) = &results.decoding {
        rows.push(
            Row::new(
                "im.floor.sign_decoding.mae_rad",
                "beyond the floor: a(t) decoded as +-cap per joint from theta(t), ef(t+1) (note 4)",
                d.mae_rad,
            )
            .unit("rad"),
        );
    }
    Ok(rows)
}

/// E(1), E(5), E(10) per head.
fn mental_rows(results: &Results) -> Vec<Row> {
    let mut rows = Vec::new();
    for head in &results.mental.heads {
        for k in [1usize, 5, 10] {
            if let (Some(m), Some(s)) = (head.mean.get(k - 1), head.std.get(k - 1)) {
                rows.push(
                    Row::new(&format!("mental.{}.e{k}", head.group), &format!("E({k}) {}", head.group), *m)
                        .spread(*s)
                        .unit(&head.unit),
                );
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

/// Which report is written: the run's own (with a second data variant beside it, if the config
/// has one), or a variant's in `variants/<name>/`.
#[derive(Debug, Clone, Copy)]
pub(super) enum Part<'a> {
    /// The run's own data, and the variant set beside them.
    Run(Option<&'a Beside>),
    /// A data variant of the run.
    Variant(&'a DataVariant),
}

/// Writes `metrics.json`, `report.md` and the figures of experiment 1 (for the run, or one of its
/// data variants), and returns what was found.
pub(super) fn write(
    run: &RunDir,
    config: &Exp1Config,
    data: &Transitions,
    results: &Results,
    part: Part,
) -> Result<Outcome> {
    let m = &config.models;
    let mut rows = model_rows(results)?;
    rows.extend(no_change_rows(data));
    let mental = mental_rows(results);
    mental_figure(run, results)?;
    let steps = ActionSteps::new(data, &config.routine);
    let beside = match part {
        Part::Run(beside) => beside,
        Part::Variant(_) => None,
    };
    let own = Outcome {
        description: describe(&config.routine),
        rows: rows.iter().chain(&steps.rows()).chain(&mental).cloned().collect(),
        steps,
    };
    let mut histograms = vec![(own.description.as_str(), &own.steps)];
    histograms.extend(beside.map(|b| (b.outcome.description.as_str(), &b.outcome.steps)));
    write_step_histograms(&run.figures()?, &histograms)?;

    let edited = crate::ExperimentConfig::One(config.clone()).is_edited()?;
    // The step rows are the run's own metrics only beside a variant, so a run without one keeps
    // its keys.
    let mut all: Vec<Row> = match beside {
        Some(_) => own.rows.clone(),
        None => rows.iter().chain(&mental).cloned().collect(),
    };
    let mut run_info = serde_json::json!({
        "experiment": 1, "run": run.name(), "preset": config.preset, "preset_edited": edited, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes,
        "fm_epochs": m.fm_train.epochs, "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s,
        "mental_windows": results.mental.windows, "threads": causarm_models::cpu_threads(),
    });
    if let Some(b) = beside {
        let name = &b.variant.name;
        all.extend(b.outcome.rows.iter().map(|r| Row { key: format!("variant.{name}.{}", r.key), ..r.clone() }));
        run_info["variant"] = serde_json::json!(name);
        run_info["closer_to_table_5_2"] = serde_json::json!(closer(&own, b)?);
    }
    write_atomic(&run.join("metrics.json"), metrics_json(&all, run_info))?;

    let title = match part {
        Part::Variant(v) => format!("Experiment 1: learning kinematics (Franka Panda), data variant `{}`", v.name),
        Part::Run(_) => "Experiment 1: learning kinematics (Franka Panda, motor babbling)".into(),
    };
    let config_fact = match part {
        Part::Variant(v) => {
            format!("the `{}` preset's data variant `{}`: {}", config.preset.name(), v.name, v.description)
        }
        Part::Run(_) => format!("the `{}` preset{}", config.preset.name(), if edited { ", edited" } else { "" }),
    };
    let mut md = Markdown::new(&title);
    md.facts(&[
        ("run", format!("`{}`", run.name())),
        ("config", config_fact),
        ("seed", config.seed.to_string()),
        (
            "data",
            format!(
                "{} transitions from {} babbling episodes (thesis: {} steps)",
                data.len(),
                config.datagen.episodes,
                Thesis::get().experiment_1.steps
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
        ("joint targets", targets_fact(config)),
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
    md.section("Joint steps a(t)").paragraph(
        "The distribution of |a_j(t)| over the seven arm joints, the share of joint steps per bin: the inverse \
         model's target.",
    );
    md.rows(&own.steps.rows()).figure("joint-step histogram", "figures/action_steps.png");
    if let Some(b) = beside {
        both_variants(&mut md, &own, b)?;
    }
    // The clips of the run (src/render.rs), when it has any.
    crate::render::add_clips(&mut md, run)?;
    write_atomic(&run.join("report.md"), md.finish())?;
    Ok(own)
}

/// How the joint targets were drawn and sent.
fn targets_fact(config: &Exp1Config) -> String {
    let r = &config.routine;
    let clip = "and clipped to the Panda's official limits, which are ~0.07 rad narrower at each end";
    match (&r.scene.servo, r.distribution) {
        (None, causarm_datagen::TargetDistribution::Normal) => format!("drawn from Table 5.1's ranges {clip}"),
        (servo, _) => {
            let servo = servo.as_ref().map_or("the MJCF's position servos".into(), |s| {
                format!(
                    "velocity-capped servos ({} rad/s, at most {} rad per step of {:.1} ms)",
                    s.max_velocity_rad_s,
                    format_value(s.max_velocity_rad_s * r.scene.step_duration_s()),
                    1e3 * r.scene.step_duration_s()
                )
            });
            format!("{}, sent to {servo}", describe(r))
        }
    }
}

/// The name of the variant whose Table 5.2 rows are closer to the thesis's.
fn closer<'a>(own: &Outcome, beside: &'a Beside) -> Result<&'a str> {
    let nearer = distance_to_table_5_2(&beside.outcome)? < distance_to_table_5_2(own)?;
    Ok(if nearer { &beside.variant.name } else { "run" })
}

/// The section that sets the run's data and its variant side by side.
fn both_variants(md: &mut Markdown, own: &Outcome, beside: &Beside) -> Result<()> {
    let (d_own, d_var) = (distance_to_table_5_2(own)?, distance_to_table_5_2(&beside.outcome)?);
    let name = &beside.variant.name;
    let closer = if d_var < d_own {
        format!("the variant `{name}` ({})", beside.outcome.description)
    } else {
        format!("the run's own data ({})", own.description)
    };
    md.section(&format!("Both data variants side by side (variant `{name}` in `variants/{name}/`)"))
        .paragraph(&format!(
            "The same stages, models and seeds on two data sets of the same size: the run's own babbling and the \
             variant `{name}` ({}). Its own report, data and models are in `variants/{name}/`.",
            beside.variant.description
        ))
        .paragraph(&side_by_side(own, &beside.outcome))
        .paragraph(&format!(
            "Closer to the thesis's Table 5.2: {closer}. Mean |log10(ours / thesis)| over the AdamW monolithic IM, \
             the pre-network, the assembly and the base IM given the true theta(t+1): {} for the run's own data, \
             {} for `{name}`.",
            format_value(d_own),
            format_value(d_var)
        ));
    let floor_key = "im.floor.given_state_and_effector.mae_rad";
    if let (Some(decoded), Some(own_floor)) =
        (value(&beside.outcome, "im.floor.sign_decoding.mae_rad"), value(own, floor_key))
        && decoded < own_floor
    {
        md.paragraph(&format!(
            "Which data can reproduce Table 5.2 at the thesis's epochs is another question: the run's own data \
             have a linear-Gaussian floor of {} rad for the monolithic IM, while on \
             `{name}`'s an estimator that knows the cap reaches {} rad (the sign-decoding row), against the \
             thesis's {}. The `thesis` preset therefore babbles as the thesis's code did.",
            format_value(own_floor),
            format_value(decoded),
            format_value(Thesis::get().experiment_1.im_monolithic_adamw_mae_rad)
        ));
    }
    let key = "im.monolithic_adamw.mae_rad";
    if let (Some(im), Some(floor)) = (value(&beside.outcome, key), value(&beside.outcome, floor_key))
        && im < floor
    {
        md.paragraph(&format!(
            "On `{name}`'s data the monolithic IM ({}) goes below the linear-Gaussian floor ({}), which is then no \
             bound: with the servos at their cap nearly every step, each joint moves by +-cap, so a(t) is one of 2^7 \
             sign patterns of known size, and the effector's change, about J a(t), tells them apart (see the \
             variant's note 4 and its sign-decoding row). The floor models a(t) as Gaussian with the data's \
             covariance, whose unknown part is spread over magnitudes that the capped data do not have.",
            format_value(im),
            format_value(floor)
        ));
    }
    Ok(())
}

fn notes(config: &Exp1Config, results: &Results) -> Vec<String> {
    let floor = &results.floor;
    let residual =
        if config.models.im.residual { "`im.residual = true`" } else { "not so here: `im.residual = false`" };
    let t = &Thesis::get().experiment_1;
    let reading = if results.decoding.is_some() {
        "; for these capped data it is no bound at all (note 4)".to_owned()
    } else {
        format!(
            ", but where it lies above the thesis's {} rad, the thesis's data had smaller or more predictable \
             actions than ours (our mean |a(t)| is the joints' no-change error above)",
            format_value(t.im_monolithic_adamw_mae_rad)
        )
    };
    let mut notes = vec![
        format!(
            "Table 5.2 lists {adam} rad under \"Monolithic\" as \"Base, 100 epochs, Adam\", but the text says the \
             monolithic IM was trained with AdamW ({adamw}) and that the pre-computation approach \"uses a base IM \
             trained first using Adam\". We read {adam} as that base IM, which is given the true theta(t+1), and \
             list it beside both rows.",
            adam = format_value(t.im_monolithic_adam_mae_rad),
            adamw = format_value(t.im_monolithic_adamw_mae_rad),
        ),
        format!(
            "The monolithic IM sees ef(t+1) (3 numbers) but must give 8 joint changes. Linearised at theta(t), \
             ef(t+1) fixes 3 directions of a(t) and leaves 4 free, so with a(t) Gaussian given theta(t) the best \
             possible MAE is {with:.3e} rad ({samples} transitions; {alone:.3e} from theta(t) alone). It is an \
             estimate, not a strict bound (the actions are not exactly Gaussian nor the kinematics linear){reading}. \
             See `docs/metrics.md`.",
            with = floor.given_state_and_effector,
            samples = floor.samples,
            alone = floor.given_state,
        ),
        format!(
            "Our pre-network predicts theta(t+1) as theta(t) plus a learned change ({residual}), which is the same \
             function as the monolithic IM's a(t), trained with the same optimiser, epochs and seed as the AdamW row \
             (compare the two rows). The assembly adds the base IM's error on top."
        ),
    ];
    if let Some(d) = &results.decoding {
        notes.push(format!(
            "The servos are capped at {cap} rad per step and the targets uniform, so nearly every joint step is \
             +-{cap}: a(t) is one of 2^7 sign patterns, not Gaussian, and the floor of note 2 is no bound. An \
             estimator that knows this weighs each pattern by how well exact forward kinematics of theta(t) + a \
             explains ef(t+1) and by the babbling's prior on each joint's direction, and takes each joint's more \
             probable sign: on {samples} transitions it gets {right:.1}% of the signs right and an MAE of {mae} \
             rad, an error some inverse model can reach. The joints it cannot tell apart move the effector little \
             (the last one, about the effector's own axis, not at all).",
            cap = format_value(d.cap_rad),
            samples = d.samples,
            right = 100.0 * d.signs_right,
            mae = format_value(d.mae_rad),
        ));
    }
    notes
}
