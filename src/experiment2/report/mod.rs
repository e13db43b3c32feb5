//! Experiment 2's report: Table 5.3 and the IM beside the thesis, knowledge extraction (heat maps,
//! dependence plots, DeepSHAP against KernelSHAP), the thesis's findings as checks, and the SHAP
//! maps scored against the simulator's interventional map.

mod measures;

use super::Exp2Config;
use super::figures::heat;
use super::relations::{NONE_SHARE, STRONG_SHARE, names, output_units};
use super::results::{ExplainResults, InterventionResults, Results};
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{Check, Markdown, Row, fm_im_facts, fm_im_rows, metrics_json_with_checks, no_change_rows};
use crate::thesis::Thesis;
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_explain::HeatMap;
use measures::{
    action_rows, crop_map, disagreements, explain_rows, findings, reduction_rows, relation_graph, relations_json,
    scores, switch_checks,
};

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_2]`).
const THESIS: &str = "experiment_2";

/// The action rows of the three maps the findings read (DeepSHAP, KernelSHAP, the simulator's
/// interventions; the latter also with the KernelSHAP rows only), and each output's unit.
struct Maps {
    deep: HeatMap,
    kernel: HeatMap,
    sim: HeatMap,
    sim_kernel_rows: HeatMap,
    units: Vec<String>,
}

impl Maps {
    fn of(data: &Transitions, e: &ExplainResults, iv: &InterventionResults) -> Result<Maps> {
        let deep = crop_map(action_rows(&e.deep, e), e)?;
        let kernel = crop_map(action_rows(&e.kernel, e), e)?;
        let n_actions = deep.inputs();
        let no = e.outputs.len();
        let sim_names = names(&iv.labels[..n_actions], &e.outputs);
        let sim = HeatMap::new(iv.map[..n_actions * no].to_vec(), sim_names.clone())?;
        let sim_k = HeatMap::new(iv.map_kernel_rows[..n_actions * no].to_vec(), sim_names)?;
        let units = output_units(&data.layout);
        Ok(Maps { deep, kernel, sim, sim_kernel_rows: sim_k, units })
    }
}

/// Writes `metrics.json`, `report.md` and the comparison figures of experiment 2, and returns the
/// rows of `metrics.json`.
pub(super) fn write(run: &RunDir, config: &Exp2Config, data: &Transitions, results: &Results) -> Result<Vec<Row>> {
    let (e, iv): (&ExplainResults, &InterventionResults) = (&results.explain, &results.interventions);
    let m = &config.models;
    let model_rows = fm_im_rows(&results.fm.cv, &results.im.cv, &data.layout, THESIS)?;
    let baselines = no_change_rows(data);
    let xrows = explain_rows(e);
    let maps = Maps::of(data, e, iv)?;
    draw_figures(run, e, iv, &maps)?;
    write_atomic(&run.join("relations.json"), relations_json(e, iv, &maps.units)?)?;
    let (reduction, reduction_table) = reduction_rows(results, data)?;
    let checks = checks(results, &maps)?;
    let sim_rows = simulator_rows(e, iv, &maps)?;

    let edited = crate::ExperimentConfig::Two(config.clone()).is_edited()?;
    let all: Vec<Row> =
        model_rows.iter().chain(&baselines).chain(&xrows).chain(&sim_rows).chain(&reduction).cloned().collect();
    let run_info = serde_json::json!({
        "experiment": 2, "run": run.name(), "preset": config.preset, "preset_edited": edited, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes, "fm_epochs": m.fm_train.epochs,
        "im_epochs": m.im_train.epochs, "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s,
        "threads": causarm_models::cpu_threads(), "none_share": NONE_SHARE, "strong_share": STRONG_SHARE,
    });
    write_atomic(&run.join("metrics.json"), metrics_json_with_checks(&all, &checks, run_info))?;

    let mut md = Markdown::new("Experiment 2: simple intuitive physics (KUKA iiwa, magnet, one cube)");
    settings(&mut md, run, config, data, results, edited);
    let rows: Vec<Row> = model_rows.into_iter().chain(baselines).collect();
    models_section(&mut md, &rows);
    knowledge_section(&mut md, &xrows);
    findings_section(&mut md, config, results, &checks);
    simulator_section(&mut md, iv, &maps, &sim_rows);
    reduction_section(&mut md, results, &reduction_table);
    // The clips of the run (src/render.rs), when it has any.
    crate::render::add_clips(&mut md, run)?;
    write_atomic(&run.join("report.md"), md.finish())?;
    Ok(all)
}

/// The heat maps and the relation graph that are not the explain stage's own.
fn draw_figures(run: &RunDir, e: &ExplainResults, iv: &InterventionResults, maps: &Maps) -> Result<()> {
    let Maps { kernel, sim, units, .. } = maps;
    super::figures::explanation_figures_of(run)?;
    let figures = run.figures()?;
    heat(&figures, "kernel_actions", kernel, "KernelSHAP: actions a(t) on s(t+1)", "mean |SHAP value|")?;
    let full_sim = HeatMap::new(iv.map.clone(), names(&iv.labels, &e.outputs))?;
    heat(
        &figures,
        "interventions",
        &full_sim,
        "simulator: mean |change of s(t+1)| under intervention",
        "mean |change|",
    )?;

    heat(&figures, "interventions_actions", sim, "simulator: actions a(t) on s(t+1)", "mean |change|")?;
    relation_graph(&figures, &maps.deep, sim, units)?;
    Ok(())
}

/// The thesis's findings, checked on each map, and the simulator's own controls.
fn checks(results: &Results, maps: &Maps) -> Result<Vec<Check>> {
    let iv = &results.interventions;
    let e = &results.explain;
    let Maps { deep, kernel, sim, units, .. } = maps;
    let (n_actions, no) = (deep.inputs(), e.outputs.len());
    let mut checks = findings(deep, units, "deep", "DeepSHAP")?;
    checks.extend(findings(kernel, units, "kernel", "KernelSHAP")?);
    checks.extend(findings(sim, units, "sim", "simulator")?);
    checks.extend(switch_checks(
        &results.switches,
        [(deep, "deep", "DeepSHAP"), (kernel, "kernel", "KernelSHAP"), (sim, "sim", "simulator")],
        &e.outputs,
        units,
    )?);
    let control = iv.map[n_actions * no..]
        .iter()
        .zip(&e.outputs)
        .filter(|(_, c)| !c.starts_with("obj_r") && !c.starts_with("obj_g") && !c.starts_with("obj_b"))
        .map(|(v, _)| *v)
        .fold(0.0, f64::max);
    checks.push(Check {
        key: "check.colour_control_moves_nothing.sim".into(),
        label: "recolouring the cube changes no non-colour output (simulator)".into(),
        value: control,
        rule: "= 0".into(),
        holds: control == 0.0,
    });
    let exact = iv.exact_restores as f64 / iv.steps.max(1) as f64;
    checks.push(Check {
        key: "check.restore_exact.sim".into(),
        label: "restored states reproduce the recorded s(t+1) bit for bit (share of steps)".into(),
        value: exact,
        rule: "= 1".into(),
        holds: iv.exact_restores == iv.steps,
    });
    Ok(checks)
}

/// SHAP scored against the simulator's map, and the simulator's own times.
fn simulator_rows(e: &ExplainResults, iv: &InterventionResults, maps: &Maps) -> Result<Vec<Row>> {
    let Maps { deep, kernel, sim, sim_kernel_rows: sim_k, units } = maps;
    let mut sim_rows = scores(deep, sim, units, "deep", "DeepSHAP")?;
    sim_rows.extend(scores(kernel, sim_k, units, "kernel", &format!("KernelSHAP ({} rows)", e.kernel_rows))?);
    sim_rows.push(
        Row::new(
            "interventions.wall_s",
            &format!("re-simulating {} states x {} interventions", iv.steps, iv.labels.len()),
            iv.wall_s,
        )
        .unit("s"),
    );
    sim_rows.push(
        Row::new("interventions.capture_wall_s", "replaying the episodes to the recorded states", iv.capture_wall_s)
            .unit("s"),
    );
    Ok(sim_rows)
}

/// The settings table.
fn settings(md: &mut Markdown, run: &RunDir, config: &Exp2Config, data: &Transitions, results: &Results, edited: bool) {
    let (m, e) = (&config.models, &results.explain);
    let [fm_fact, im_fact] =
        fm_im_facts((&m.fm, &m.fm_train), (&m.im, &m.im_train), results.fm.wall_s, results.im.wall_s);
    md.facts(&[
        ("run", format!("`{}`", run.name())),
        ("config", format!("the `{}` preset{}", config.preset.name(), if edited { ", edited" } else { "" })),
        ("seed", config.seed.to_string()),
        (
            "data",
            format!(
                "{} transitions from {} magnet-play episodes (thesis: {} x {})",
                data.len(),
                config.datagen.episodes,
                Thesis::get().experiment_2.episodes,
                Thesis::get().experiment_2.steps_per_episode
            ),
        ),
        ("validation", format!("{}-fold cross-validation by episode", m.folds)),
        fm_fact,
        im_fact,
        (
            "knowledge extraction",
            format!(
                "fold 0's FM; {} held-out rows; DeepSHAP against {} training rows; KernelSHAP on the first {} \
             rows against {}",
                e.rows.len(),
                e.background_rows,
                e.kernel_rows,
                e.kernel_background_rows
            ),
        ),
    ]);
}

fn models_section(md: &mut Markdown, rows: &[Row]) {
    md.section("Forward and inverse models (Table 5.3; MAE, mean ± sd over folds)")
        .paragraph(
            "Rotation errors are on wrapped differences. The baselines predict s(t+1) = s(t) over all transitions. \
             Experiment 1's inverse-model floor does not apply here: there the monolithic IM sees the effector's 3-D \
             position at t+1 and must recover seven joint actions, which leaves four directions free; here it sees the \
             effector's position and rotation (six numbers) and six joints move (theta_6 is locked), so to first order \
             s(t+1) leaves no direction of the action free.",
        )
        .rows(rows);
}

fn knowledge_section(md: &mut Markdown, xrows: &[Row]) {
    md.section("Knowledge extraction (Figs. 5.2, 5.4, 5.5)")
        .rows(xrows)
        .figure("full heat map", "figures/shap_heat_map.png")
        .figure("action crop", "figures/shap_actions.png")
        .figure("KernelSHAP action crop", "figures/kernel_actions.png")
        .figure("dependence plots", "figures/shap_dependence_thesis.png")
        .paragraph(
            "One grid per action over every output: `figures/shap_dependence_<action>.png`. The \
             attribution tensors are `models/shap_deep.npy` and `models/shap_kernel.npy` (`[row, input, \
             output]`, labels in `.labels.json`).",
        );
}

fn findings_section(md: &mut Markdown, config: &Exp2Config, results: &Results, checks: &[Check]) {
    let m = &config.models;
    md.section("The thesis's findings, measured")
        .paragraph(&format!(
            "Each number is a cell (or the largest of some cells) of the action rows of a map, as a share \
             of that map's scale in the cell's unit: its largest cell among the outputs of the same unit \
             (m, rad, or 1 for colour and magnet). The rule, the same for every map: below {NONE_SHARE} is \
             no relation, {STRONG_SHARE} or more a strong one. Per unit because a map mixes units, as the \
             thesis's did: a magnet switch moves mgt by 1 where a joint action moves its joint by some \
             0.05 rad, so a single scale would make every verdict on metres and radians hang on how many \
             switches the sample holds."
        ))
        .paragraph(&format!(
            "The thesis reads a_mgt -> o_z off the rows where the magnet switches (\"prevalently null ... \
             when it does, it significantly contributes to o_z\"); a_mgt is 0 on all other rows, so over \
             every explained row its mean is small. The rows *where the magnet switches* are fold 0's \
             held-out transitions with a_mgt = +-1 ({} of them, {:.1}% of the split; up to {} evenly \
             spaced explained), by DeepSHAP and KernelSHAP against the same backgrounds, and in the \
             simulator with the switch undone (the magnet kept as it was) in the restored state; each is a \
             share of that method's map above.",
            results.switches.rows.len(),
            100.0 * results.switches.switch_share,
            m.explain.rows
        ))
        .checks(checks);
}

fn simulator_section(md: &mut Markdown, iv: &InterventionResults, maps: &Maps, sim_rows: &[Row]) {
    let mut notes = disagreements(&maps.deep, &maps.sim, &maps.units);
    if notes.is_empty() {
        notes.push("DeepSHAP and the simulator agree on every relation by the threshold rule.".into());
    }
    md.section("Beyond the thesis: SHAP against the simulator")
        .paragraph(&format!(
            "The {} explained states were restored in the simulator (by replaying their episodes from the \
             seed); each action was set to its value in a training transition drawn at random, as \
             interventional SHAP replaces a feature by background values (a joint target shifted by the \
             difference, the magnet switch replaced) and the cube recoloured as the control, and one step \
             re-simulated. The interventional map is the mean |change| of s(t+1). {} of {} restored states \
             reproduced the recorded s(t+1) bit for bit.",
            iv.steps, iv.exact_restores, iv.steps
        ))
        .rows(sim_rows)
        .figure("interventional map", "figures/interventions.png")
        .figure("interventional map, actions only (own colour scale)", "figures/interventions_actions.png")
        .paragraph(
            "Relations on which DeepSHAP and the simulator disagree (largest first); a SHAP-only relation \
             is a correlation through the data (the policy's actions depend on the state), a \
             simulator-only one a relation the model did not learn or the data rarely show, or one it \
             rightly lacks: the simulator intervenes on a joint's servo target, and through the arm's \
             dynamics that changes how far the other joints get in the step, while the FM is given every \
             joint's achieved change a(t) and has no such path (a_i -> theta_j, i != j):",
        )
        .notes(&notes)
        .paragraph(
            "`relations.json` holds every edge input -> output with its DeepSHAP, KernelSHAP and \
             interventional strength, share and verdict (the rule is stated in the file); the graph draws \
             the action -> state edges that DeepSHAP or the simulator finds.",
        )
        .figure("relation graph", "figures/relations.png");
}

fn reduction_section(md: &mut Markdown, results: &Results, reduction_table: &str) {
    let r = &results.reduction;
    let dropped: Vec<String> = r.dropped.iter().map(|(c, why)| format!("`{c}` ({why})")).collect();
    md.section("State reduction")
        .paragraph(&format!(
            "Dropped: {}. *both*: SHAP and the simulator call it unrelated by the threshold rule (an \
             action that moves nothing; a state feature no action moves and that informs no other output); \
             *simulator*: one of the thesis's unrelated features (colour, theta_6, a_6) that the simulator \
             calls unrelated while SHAP does not. FM and IM were retrained on the reduced layout \
             (`models/reduced_layout.json`; checkpoints `models/jobs/fm_reduced-fold<i>.ckpt`, \
             `im-reduced_monolithic_adamw-fold<i>.ckpt`) with the same folds and settings ({:.0} s for the \
             stage). A head that lost columns averages over fewer columns. Training times are wall times \
             of models trained at different moments of the run, folds side by side; on a machine shared \
             with other jobs they compare only roughly.",
            dropped.join(", "),
            r.wall_s
        ))
        .paragraph(reduction_table);
}
