//! Experiment 2's report: Table 5.3 and the IM beside the thesis, knowledge extraction (heat maps,
//! dependence plots, DeepSHAP against KernelSHAP), the thesis's findings as checks, and the SHAP
//! maps scored against the simulator's interventional map.

use super::Exp2Config;
use super::figures::{both, heat};
use super::relations::{
    NONE_SHARE, Relations, STRONG_SHARE, action_inputs, index, names, output_units, share_of, unit_scales,
};
use super::results::{ExplainResults, InterventionResults, ReductionResults, Results, SwitchResults};
use crate::pipeline::{RunDir, write_atomic};
use crate::report::{
    Check, Markdown, Row, fm_im_rows, mae_suffix, metrics_json_with_checks, no_change_rows, over_folds,
};
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_explain::{GraphStyle, HeatMap, RelationEdge, RelationGraph, heat_map_agreement, write_relation_graph};
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_layout::{Group, Layout};
use causarm_models::CvReport;
use std::path::Path;

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_2]`).
const THESIS: &str = "experiment_2";

/// The action rows of a `[input][output]` map.
fn action_rows(map: &[f64], e: &ExplainResults) -> Vec<f64> {
    let no = e.outputs.len();
    map[action_inputs(&e.inputs, &e.outputs).start * no..].to_vec()
}

/// The action crop as a labelled heat map.
fn crop_map(values: Vec<f64>, e: &ExplainResults) -> Result<HeatMap> {
    let actions = &e.inputs[action_inputs(&e.inputs, &e.outputs)];
    Ok(HeatMap::new(values, names(actions, &e.outputs))?)
}

/// The thesis's findings checked on one map (`method`: `deep`, `kernel` or `sim`).
fn findings(map: &HeatMap, units: &[String], method: &str, label: &str) -> Result<Vec<Check>> {
    let r = Relations::new(map, units);
    let outputs: Vec<&str> = map.names().outputs().iter().map(String::as_str).collect();
    let actions: Vec<&str> = map.names().inputs().iter().map(String::as_str).collect();
    let colour = ["obj_r_next", "obj_g_next", "obj_b_next"];
    let none = format!("< {NONE_SHARE} of the map's scale");
    let strong = format!(">= {STRONG_SHARE} of the map's scale");
    let mut a6_or_theta6 = r.row_share("a_6", &outputs)?;
    for a in &actions {
        a6_or_theta6 = a6_or_theta6.max(r.share(a, "theta_6_next")?);
    }
    let mut colour_share: f64 = 0.0;
    for a in &actions {
        colour_share = colour_share.max(r.row_share(a, &colour)?);
    }
    let c = |key: &str, finding: &str, value: f64, rule: &str, holds: bool| Check {
        key: format!("check.{key}.{method}"),
        label: format!("{finding} ({label})"),
        value,
        rule: rule.into(),
        holds,
    };
    let strong_check = |key: &str, finding: &str, a: &str, o: &str| -> Result<Check> {
        let v = r.share(a, o)?;
        Ok(c(key, finding, v, &strong, v >= STRONG_SHARE))
    };
    Ok(vec![
        c("theta6_a6_unrelated", "theta_6 / a_6 related to nothing", a6_or_theta6, &none, a6_or_theta6 < NONE_SHARE),
        c("colour_unaffected", "object colour affected by no action", colour_share, &none, colour_share < NONE_SHARE),
        strong_check("a0_theta0_strong", "a_0 strong on theta_0", "a_0", "theta_0_next")?,
        strong_check("a0_ox_strong", "a_0 strong on o_x", "a_0", "obj_x_next")?,
        strong_check("amgt_oz_strong", "a_mgt strong on o_z", "a_mgt", "obj_z_next")?,
        {
            let v = r.share("a_2", "obj_b_next")?;
            c("a2_ob_none", "a_2 none on o_B", v, &none, v < NONE_SHARE)
        },
    ])
}

/// a_mgt on o_z where the magnet switches, by each method (`maps`: its map, key and label, in
/// the order DeepSHAP, KernelSHAP, simulator), as a share of that method's map of all explained
/// rows (its scale for metres): the thesis's conditional finding read by the same threshold rule.
fn switch_checks(
    s: &SwitchResults,
    maps: [(&HeatMap, &str, &str); 3],
    outputs: &[String],
    units: &[String],
) -> Result<Vec<Check>> {
    let oz = index(outputs, "obj_z_next")?;
    let rule = format!(">= {STRONG_SHARE} of the map's scale");
    let rows = [s.rows.len(), s.rows.len().min(s.kernel_rows), s.rows.len()];
    Ok(maps
        .iter()
        .zip([&s.deep, &s.kernel, &s.sim])
        .zip(rows)
        .map(|(((map, method, label), row), n)| {
            let scale = Relations::new(map, units).scale[oz];
            let value = if row.is_empty() { 0.0 } else { share_of(row[oz], scale) };
            Check {
                key: format!("check.amgt_oz_strong_on_switch.{method}"),
                label: format!(
                    "a_mgt strong on o_z where the magnet switches ({label}; {n} rows, {:.1}% of the held-out split)",
                    100.0 * s.switch_share
                ),
                value,
                rule: rule.clone(),
                holds: value >= STRONG_SHARE,
            }
        })
        .collect())
}

/// A SHAP action crop scored against the interventional map: rank and linear correlation of the
/// cells, and precision / recall / F1 of the relations present (the threshold rule on each map).
fn scores(shap: &HeatMap, sim: &HeatMap, units: &[String], method: &str, label: &str) -> Result<Vec<Row>> {
    let a = heat_map_agreement(shap, sim)?;
    let (p, s) = (Relations::new(shap, units).present(), Relations::new(sim, units).present());
    let tp = p.iter().zip(&s).filter(|(a, b)| **a && **b).count() as f64;
    let (np, ns) = (p.iter().filter(|v| **v).count() as f64, s.iter().filter(|v| **v).count() as f64);
    let precision = if np > 0.0 { tp / np } else { 0.0 };
    let recall = if ns > 0.0 { tp / ns } else { 0.0 };
    let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    let row = |k: &str, what: &str, v: f64| Row {
        lower_is_better: false,
        ..Row::new(&format!("vs_sim.{method}.{k}"), &format!("{label} vs simulator: {what}"), v, None, None, "1")
    };
    Ok(vec![
        row("spearman", "Spearman of the cells", a.spearman),
        row("pearson", "Pearson of the cells", a.pearson),
        row("precision", "precision of relations", precision),
        row("recall", "recall of relations", recall),
        row("f1", "F1 of relations", f1),
    ])
}

/// Where SHAP and the simulator disagree on a relation, largest first.
fn disagreements(shap: &HeatMap, sim: &HeatMap, units: &[String]) -> Vec<String> {
    let (rs, ri) = (Relations::new(shap, units), Relations::new(sim, units));
    let (p, s) = (rs.present(), ri.present());
    let no = shap.outputs();
    let mut cells: Vec<(f64, String)> = Vec::new();
    for (k, (a, b)) in p.iter().zip(&s).enumerate() {
        if a != b {
            let (i, o) = (k / no, k % no);
            let (si, ss) = (rs.share_at(i, o), ri.share_at(i, o));
            let what = if *a { "SHAP only" } else { "simulator only" };
            let name = format!("{} -> {}", shap.names().inputs()[i], shap.names().outputs()[o]);
            cells.push((si.max(ss), format!("{name}: {what} (SHAP {si:.3}, simulator {ss:.3} of their scales)")));
        }
    }
    cells.sort_by(|a, b| b.0.total_cmp(&a.0));
    cells.into_iter().take(8).map(|c| c.1).collect()
}

fn explain_rows(e: &ExplainResults) -> Vec<Row> {
    let a = &e.agreement;
    let higher = |r: Row| Row { lower_is_better: false, ..r };
    vec![
        Row::new(
            "shap.deep.wall_s",
            &format!("DeepSHAP wall time, {} rows x {} background", e.rows.len(), e.background_rows),
            e.deep_wall_s,
            None,
            Some(&format!("{THESIS}.deepshap_seconds")),
            "s",
        ),
        Row::new(
            "shap.kernel.wall_s",
            &format!(
                "KernelSHAP wall time, {} rows x {} background (thesis: 200 rows)",
                e.kernel_rows, e.kernel_background_rows
            ),
            e.kernel_wall_s,
            None,
            Some(&format!("{THESIS}.kernelshap_seconds")),
            "s",
        ),
        Row::new(
            "shap.deep.efficiency_gap",
            "DeepSHAP largest efficiency gap",
            e.deep_efficiency_gap,
            None,
            None,
            "output units",
        ),
        higher(Row::new(
            "shap.agreement.spearman",
            "DeepSHAP vs KernelSHAP heat maps: Spearman",
            a.spearman,
            None,
            None,
            "1",
        )),
        higher(Row::new(
            "shap.agreement.pearson",
            "DeepSHAP vs KernelSHAP heat maps: Pearson",
            a.pearson,
            None,
            None,
            "1",
        )),
        Row::new(
            "shap.agreement.max_abs_diff",
            "DeepSHAP vs KernelSHAP: largest cell difference",
            a.max_abs_diff,
            None,
            None,
            "output units",
        ),
        Row::new(
            "shap.agreement.max_rel_diff",
            "DeepSHAP vs KernelSHAP: largest cell difference / max",
            a.max_rel_diff,
            None,
            None,
            "1",
        ),
    ]
}

/// Mean training wall time of one model over the folds (s).
fn mean_train_s(cv: &CvReport) -> f64 {
    cv.training.iter().map(|r| r.wall_s).sum::<f64>() / cv.training.len().max(1) as f64
}

/// The state reduction beside the full models: metrics rows, and the report's table (head, full,
/// reduced) as Markdown.
fn reduction_rows(results: &Results, data: &Transitions) -> Result<(Vec<Row>, String)> {
    let r: &ReductionResults = &results.reduction;
    let (full_fm, full_im) = (&results.fm.cv, &results.im.cv);
    let mut rows = Vec::new();
    let mut table = String::from("| figure | full | reduced | unit |\n|---|---|---|---|\n");
    let cell = |(m, s): (f64, f64)| format!("{} ± {}", crate::report::format_value(m), crate::report::format_value(s));
    let mut line = |label: &str, full: String, reduced: String, unit: &str| {
        table.push_str(&format!("| {label} | {full} | {reduced} | {unit} |\n"));
    };
    // A head that lost columns averages over fewer of them: say so beside its figure.
    let of_columns = |kept: usize, all: usize| {
        if kept < all { format!(" ({kept} of {all} columns)") } else { String::new() }
    };
    for (group, _) in data.layout.state_groups() {
        let full = cell(over_folds(full_fm, &group.name)?);
        let reduced = match r.layout.group(&group.name) {
            Some(g) => {
                let (m, sd) = over_folds(&r.fm, &g.name)?;
                let key = format!("reduced.fm.{}.mae{}", g.name, mae_suffix(&g.unit));
                rows.push(Row::new(&key, &format!("reduced FM {} MAE", g.name), m, Some(sd), None, &g.unit));
                format!("{}{}", cell((m, sd)), of_columns(g.len(), group.len()))
            }
            None => "dropped".into(),
        };
        line(&format!("FM {} MAE", group.name), full, reduced, &group.unit);
    }
    let action_len = |layout: &Layout, name: &str| layout.action_group(name).map_or(0, Group::len);
    for (head, key, unit) in [(JOINTS, "joints.mae_rad", "rad"), (MAGNET, "magnet.mae", "1")] {
        let (m, sd) = over_folds(&r.im, head)?;
        rows.push(Row::new(&format!("reduced.im.{key}"), &format!("reduced IM {head} MAE"), m, Some(sd), None, unit));
        let cols = of_columns(action_len(&r.layout, head), action_len(&data.layout, head));
        line(&format!("IM {head} MAE"), cell(over_folds(full_im, head)?), format!("{}{cols}", cell((m, sd))), unit);
    }
    let counts = [
        ("fm.params", "FM parameters", r.full_fm_params, r.fm_params),
        ("im.params", "IM parameters", r.full_im_params, r.im_params),
    ];
    for (key, label, full, reduced) in counts {
        rows.push(Row::new(key, label, full as f64, None, None, "1"));
        rows.push(Row::new(&format!("reduced.{key}"), &format!("reduced {label}"), reduced as f64, None, None, "1"));
        line(label, full.to_string(), reduced.to_string(), "1");
    }
    let times = [
        ("fm.train_s", "FM training, one fold", mean_train_s(full_fm), mean_train_s(&r.fm)),
        ("im.train_s", "IM training, one fold", mean_train_s(full_im), mean_train_s(&r.im)),
    ];
    for (key, label, full, reduced) in times {
        rows.push(Row::new(key, &format!("{label} (mean)"), full, None, None, "s"));
        rows.push(Row::new(&format!("reduced.{key}"), &format!("reduced {label} (mean)"), reduced, None, None, "s"));
        line(&format!("{label} (mean)"), crate::report::format_value(full), crate::report::format_value(reduced), "s");
    }
    rows.push(Row::new("reduced.dropped_columns", "columns dropped", r.dropped.len() as f64, None, None, "1"));
    Ok((rows, table))
}

/// A cell's verdict by the threshold rule, from its share of its map's scale.
fn verdict(share: f64) -> &'static str {
    if share < NONE_SHARE {
        "none"
    } else if share >= STRONG_SHARE {
        "strong"
    } else {
        "weak"
    }
}

/// `relations.json`: every edge input -> output with its DeepSHAP, KernelSHAP and (for the
/// actions) interventional strength, share of its map's scale and verdict; and the rule.
fn relations_json(e: &ExplainResults, iv: &InterventionResults, units: &[String]) -> Result<String> {
    let (ni, no) = (e.inputs.len(), e.outputs.len());
    let first_action = action_inputs(&e.inputs, &e.outputs).start;
    let n_sim = ni - first_action;
    // Scales per output unit: the action rows' largest cell for an action (as the checks read
    // it), the whole map's for a state feature.
    let scales = |map: &[f64]| (unit_scales(map, first_action..ni, units), unit_scales(map, 0..ni, units));
    let (deep_scales, kernel_scales) = (scales(&e.deep), scales(&e.kernel));
    let sim_scale = unit_scales(&iv.map, 0..n_sim, units);
    let mut edges = Vec::new();
    for i in 0..ni {
        let action = i >= first_action;
        for o in 0..no {
            let method = |map: &[f64], (of_actions, of_all): &(Vec<f64>, Vec<f64>)| {
                let v = map[i * no + o];
                let sh = share_of(v, if action { of_actions[o] } else { of_all[o] });
                serde_json::json!({ "mean_abs": v, "share": sh, "verdict": verdict(sh) })
            };
            let sim = if action {
                let v = iv.map[(i - first_action) * no + o];
                let sh = share_of(v, sim_scale[o]);
                serde_json::json!({ "mean_abs_change": v, "share": sh, "verdict": verdict(sh) })
            } else {
                serde_json::Value::Null
            };
            edges.push(serde_json::json!({
                "input": e.inputs[i], "output": e.outputs[o], "input_is_action": action,
                "deep": method(&e.deep, &deep_scales), "kernel": method(&e.kernel, &kernel_scales), "sim": sim,
            }));
        }
    }
    let doc = serde_json::json!({
        "rule": format!(
            "share = cell / scale, the scale being the largest cell among the outputs of the cell's unit (m, rad, 1) \
             of the map's action rows for an action input and of the whole map for a state input; share < \
             {NONE_SHARE}: none, share >= {STRONG_SHARE}: strong, else weak"
        ),
        "none_share": NONE_SHARE,
        "strong_share": STRONG_SHARE,
        "deep": { "rows": e.rows.len(), "background_rows": e.background_rows },
        "kernel": { "rows": e.kernel_rows, "background_rows": e.kernel_background_rows },
        "sim": { "states": iv.steps, "interventions": iv.labels[..n_sim].to_vec() },
        "edges": edges,
    });
    Ok(serde_json::to_string_pretty(&doc)?)
}

/// The action -> state relations as a bipartite graph: an edge where DeepSHAP or the simulator
/// finds a relation (share >= [`NONE_SHARE`]), its width the larger of the two shares, its
/// colour whether both, only DeepSHAP or only the simulator find it.
fn relation_graph(figures: &Path, deep: &HeatMap, sim: &HeatMap, units: &[String]) -> Result<()> {
    let (rd, rs) = (Relations::new(deep, units), Relations::new(sim, units));
    let no = deep.outputs();
    let mut edges = Vec::new();
    for i in 0..deep.inputs() {
        for o in 0..no {
            let (d, s) = (rd.share_at(i, o), rs.share_at(i, o));
            let kind = match (d >= NONE_SHARE, s >= NONE_SHARE) {
                (true, true) => 0,
                (true, false) => 1,
                (false, true) => 2,
                (false, false) => continue,
            };
            edges.push(RelationEdge { from: i, to: o, strength: d.max(s), kind });
        }
    }
    let graph = RelationGraph {
        left: deep.names().inputs().to_vec(),
        right: deep.names().outputs().to_vec(),
        edges,
        kinds: vec![
            ("DeepSHAP and simulator".into(), (40, 40, 40)),
            ("DeepSHAP only".into(), (230, 120, 0)),
            ("simulator only".into(), (30, 110, 220)),
        ],
    };
    let style = GraphStyle {
        title: format!("a(t) -> s(t+1): relations >= {NONE_SHARE} of a map's scale"),
        left_label: "action a(t)".into(),
        right_label: "state s(t+1)   (width: the larger share)".into(),
        ..GraphStyle::default()
    };
    both(figures, "relations", |p| Ok(write_relation_graph(&graph, p, &style)?))
}

/// Writes `metrics.json`, `report.md` and the comparison figures of experiment 2, and returns the
/// rows of `metrics.json`.
pub(super) fn write(run: &RunDir, config: &Exp2Config, data: &Transitions, results: &Results) -> Result<Vec<Row>> {
    let (e, iv): (&ExplainResults, &InterventionResults) = (&results.explain, &results.interventions);
    let m = &config.models;
    let mut rows = fm_im_rows(&results.fm.cv, &results.im.cv, &data.layout, THESIS)?;
    let baselines = no_change_rows(data);
    let xrows = explain_rows(e);

    let deep = crop_map(action_rows(&e.deep, e), e)?;
    let kernel = crop_map(action_rows(&e.kernel, e), e)?;
    let n_actions = deep.inputs();
    let no = e.outputs.len();
    let sim_names = names(&iv.labels[..n_actions], &e.outputs);
    let sim = HeatMap::new(iv.map[..n_actions * no].to_vec(), sim_names.clone())?;
    let sim_k = HeatMap::new(iv.map_kernel_rows[..n_actions * no].to_vec(), sim_names)?;
    super::figures::explanation_figures_of(run)?;
    let figures = run.figures()?;
    heat(&figures, "kernel_actions", &kernel, "KernelSHAP: actions a(t) on s(t+1)", "mean |SHAP value|")?;
    let full_sim = HeatMap::new(iv.map.clone(), names(&iv.labels, &e.outputs))?;
    heat(
        &figures,
        "interventions",
        &full_sim,
        "simulator: mean |change of s(t+1)| under intervention",
        "mean |change|",
    )?;

    heat(&figures, "interventions_actions", &sim, "simulator: actions a(t) on s(t+1)", "mean |change|")?;
    let units = output_units(&data.layout);
    relation_graph(&figures, &deep, &sim, &units)?;
    write_atomic(&run.join("relations.json"), relations_json(e, iv, &units)?)?;
    let (reduction, reduction_table) = reduction_rows(results, data)?;

    let mut checks = findings(&deep, &units, "deep", "DeepSHAP")?;
    checks.extend(findings(&kernel, &units, "kernel", "KernelSHAP")?);
    checks.extend(findings(&sim, &units, "sim", "simulator")?);
    checks.extend(switch_checks(
        &results.switches,
        [(&deep, "deep", "DeepSHAP"), (&kernel, "kernel", "KernelSHAP"), (&sim, "sim", "simulator")],
        &e.outputs,
        &units,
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

    let mut sim_rows = scores(&deep, &sim, &units, "deep", "DeepSHAP")?;
    sim_rows.extend(scores(&kernel, &sim_k, &units, "kernel", &format!("KernelSHAP ({} rows)", e.kernel_rows))?);
    sim_rows.push(Row::new(
        "interventions.wall_s",
        &format!("re-simulating {} states x {} interventions", iv.steps, iv.labels.len()),
        iv.wall_s,
        None,
        None,
        "s",
    ));
    sim_rows.push(Row::new(
        "interventions.capture_wall_s",
        "replaying the episodes to the recorded states",
        iv.capture_wall_s,
        None,
        None,
        "s",
    ));

    let edited = crate::ExperimentConfig::Two(config.clone()).is_edited()?;
    let all: Vec<Row> =
        rows.iter().chain(&baselines).chain(&xrows).chain(&sim_rows).chain(&reduction).cloned().collect();
    let run_info = serde_json::json!({
        "experiment": 2, "run": run.name(), "preset": config.preset, "preset_edited": edited, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes, "fm_epochs": m.fm_train.epochs,
        "im_epochs": m.im_train.epochs, "fm_wall_s": results.fm.wall_s, "im_wall_s": results.im.wall_s,
        "threads": causarm_models::cpu_threads(), "none_share": NONE_SHARE, "strong_share": STRONG_SHARE,
    });
    write_atomic(&run.join("metrics.json"), metrics_json_with_checks(&all, &checks, run_info))?;

    let mut md = Markdown::new("Experiment 2: simple intuitive physics (KUKA iiwa, magnet, one cube)");
    md.facts(&[
        ("run", format!("`{}`", run.name())),
        ("config", format!("the `{}` preset{}", config.preset.name(), if edited { ", edited" } else { "" })),
        ("seed", config.seed.to_string()),
        ("data", format!("{} transitions from {} magnet-play episodes (thesis: 4,000 x 500)", data.len(), config.datagen.episodes)),
        ("validation", format!("{}-fold cross-validation by episode", m.folds)),
        ("FM", format!("trunk {:?}, heads {:?}, {:?}; {} epochs ({:.0} s for all folds and the all-data FM)", m.fm.trunk, m.fm.head, m.fm.activation, m.fm_train.epochs, results.fm.wall_s)),
        ("IM", format!("monolithic, hidden {:?}, {} epochs of {:?} ({:.0} s)", m.im.hidden, m.im_train.epochs, m.im_train.optimizer.kind, results.im.wall_s)),
        ("knowledge extraction", format!("fold 0's FM; {} held-out rows; DeepSHAP against {} training rows; KernelSHAP on the first {} rows against {}", e.rows.len(), e.background_rows, e.kernel_rows, e.kernel_background_rows)),
    ]);
    rows.extend(baselines);
    md.section("Forward and inverse models (Table 5.3; MAE, mean ± sd over folds)")
        .paragraph(
            "Rotation errors are on wrapped differences. The baselines predict s(t+1) = s(t) over all transitions. \
             Experiment 1's inverse-model floor does not apply here: there the monolithic IM sees the effector's 3-D \
             position at t+1 and must recover seven joint actions, which leaves four directions free; here it sees the \
             effector's position and rotation (six numbers) and six joints move (theta_6 is locked), so to first order \
             s(t+1) leaves no direction of the action free.",
        )
        .rows(&rows);
    md.section("Knowledge extraction (Figs. 5.2, 5.4, 5.5)")
        .rows(&xrows)
        .figure("full heat map", "figures/shap_heat_map.png")
        .figure("action crop", "figures/shap_actions.png")
        .figure("KernelSHAP action crop", "figures/kernel_actions.png")
        .figure("dependence plots", "figures/shap_dependence_thesis.png")
        .paragraph("One grid per action over every output: `figures/shap_dependence_<action>.png`. The attribution tensors are `models/shap_deep.npy` and `models/shap_kernel.npy` (`[row, input, output]`, labels in `.labels.json`).");
    md.section("The thesis's findings, measured")
        .paragraph(&format!("Each number is a cell (or the largest of some cells) of the action rows of a map, as a share of that map's scale in the cell's unit: its largest cell among the outputs of the same unit (m, rad, or 1 for colour and magnet). The rule, the same for every map: below {NONE_SHARE} is no relation, {STRONG_SHARE} or more a strong one. Per unit because a map mixes units, as the thesis's did: a magnet switch moves mgt by 1 where a joint action moves its joint by some 0.05 rad, so a single scale would make every verdict on metres and radians hang on how many switches the sample holds."))
        .paragraph(&format!("The thesis reads a_mgt -> o_z off the rows where the magnet switches (\"prevalently null ... when it does, it significantly contributes to o_z\"); a_mgt is 0 on all other rows, so over every explained row its mean is small. The rows *where the magnet switches* are fold 0's held-out transitions with a_mgt = +-1 ({} of them, {:.1}% of the split; up to {} evenly spaced explained), by DeepSHAP and KernelSHAP against the same backgrounds, and in the simulator with the switch undone (the magnet kept as it was) in the restored state; each is a share of that method's map above.", results.switches.rows.len(), 100.0 * results.switches.switch_share, m.explain.rows))
        .checks(&checks);
    let mut notes = disagreements(&deep, &sim, &units);
    if notes.is_empty() {
        notes.push("DeepSHAP and the simulator agree on every relation by the threshold rule.".into());
    }
    md.section("Beyond the thesis: SHAP against the simulator")
        .paragraph(&format!("The {} explained states were restored in the simulator (by replaying their episodes from the seed); each action was set to its value in a training transition drawn at random, as interventional SHAP replaces a feature by background values (a joint target shifted by the difference, the magnet switch replaced) and the cube recoloured as the control, and one step re-simulated. The interventional map is the mean |change| of s(t+1). {} of {} restored states reproduced the recorded s(t+1) bit for bit.", iv.steps, iv.exact_restores, iv.steps))
        .rows(&sim_rows)
        .figure("interventional map", "figures/interventions.png")
        .figure("interventional map, actions only (own colour scale)", "figures/interventions_actions.png")
        .paragraph("Relations on which DeepSHAP and the simulator disagree (largest first); a SHAP-only relation is a correlation through the data (the policy's actions depend on the state), a simulator-only one a relation the model did not learn or the data rarely show, or one it rightly lacks: the simulator intervenes on a joint's servo target, and through the arm's dynamics that changes how far the other joints get in the step, while the FM is given every joint's achieved change a(t) and has no such path (a_i -> theta_j, i != j):")
        .notes(&notes)
        .paragraph("`relations.json` holds every edge input -> output with its DeepSHAP, KernelSHAP and interventional strength, share and verdict (the rule is stated in the file); the graph draws the action -> state edges that DeepSHAP or the simulator finds.")
        .figure("relation graph", "figures/relations.png");
    let r = &results.reduction;
    let dropped: Vec<String> = r.dropped.iter().map(|(c, why)| format!("`{c}` ({why})")).collect();
    md.section("State reduction")
        .paragraph(&format!("Dropped: {}. *both*: SHAP and the simulator call it unrelated by the threshold rule (an action that moves nothing; a state feature no action moves and that informs no other output); *simulator*: one of the thesis's unrelated features (colour, theta_6, a_6) that the simulator calls unrelated while SHAP does not. FM and IM were retrained on the reduced layout (`models/reduced_layout.json`; checkpoints `models/jobs/fm_reduced-fold<i>.ckpt`, `im-reduced_monolithic_adamw-fold<i>.ckpt`) with the same folds and settings ({:.0} s for the stage). A head that lost columns averages over fewer columns. Training times are wall times of models trained at different moments of the run, folds side by side; on a machine shared with other jobs they compare only roughly.", dropped.join(", "), r.wall_s))
        .paragraph(&reduction_table);
    // The clips of the run (src/render.rs), when it has any.
    crate::render::add_clips(&mut md, run)?;
    write_atomic(&run.join("report.md"), md.finish())?;
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_output_is_scaled_by_the_largest_cell_of_its_unit_among_the_rows_asked() {
        let units: Vec<String> = ["m", "m", "rad", "1"].map(String::from).to_vec();
        // Two inputs x four outputs; the second input's magnet cell (unit 1) is by far the largest.
        let map = [0.02, 0.01, 0.04, 0.0, 0.005, 0.03, 0.01, 1.0];
        assert_eq!(unit_scales(&map, 0..2, &units), vec![0.03, 0.03, 0.04, 1.0]);
        // Only the first input: its own cells set the scales, a zero scale stays zero.
        assert_eq!(unit_scales(&map, 0..1, &units), vec![0.02, 0.02, 0.04, 0.0]);
        // A metre cell's share ignores the magnet: 0.01 m of 0.03 m.
        assert!((share_of(map[1], 0.03) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(share_of(0.5, 0.0), 0.0);
        let layout = causarm_layout::Layout::experiment_2();
        let units = output_units(&layout);
        assert_eq!(units.len(), layout.state_dim());
        let theta0 = layout.state_columns().iter().position(|c| *c == "theta_0").unwrap();
        assert_eq!(units[theta0], "rad");
    }
}
