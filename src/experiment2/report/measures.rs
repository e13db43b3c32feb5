//! The measures behind experiment 2's report: the action crops of the maps, the thesis's
//! findings and the simulator's scores on them, the reduction's rows, `relations.json` and the
//! relation graph.

use super::super::figures::both;
use super::super::relations::{
    NONE_SHARE, Relations, STRONG_SHARE, action_inputs, index, names, share_of, unit_scales,
};
use super::super::results::{ExplainResults, InterventionResults, ReductionResults, Results, SwitchResults};
use crate::report::{Check, Row, mae_suffix, over_folds};
use anyhow::Result;
use causarm_dataset::Transitions;
use causarm_explain::{HeatMap, heat_map_agreement};
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_layout::{Group, Layout};
use causarm_models::CvReport;
use causarm_plot::{GraphStyle, RelationEdge, RelationGraph, write_relation_graph};
use std::path::Path;

/// The thesis's keys (`docs/thesis-results.toml`, `[experiment_2]`).
const THESIS: &str = "experiment_2";

/// The action rows of a `[input][output]` map.
pub(super) fn action_rows(map: &[f64], e: &ExplainResults) -> Vec<f64> {
    let no = e.outputs.len();
    map[action_inputs(&e.inputs, &e.outputs).start * no..].to_vec()
}

/// The action crop as a labelled heat map.
pub(super) fn crop_map(values: Vec<f64>, e: &ExplainResults) -> Result<HeatMap> {
    let actions = &e.inputs[action_inputs(&e.inputs, &e.outputs)];
    Ok(HeatMap::new(values, names(actions, &e.outputs))?)
}

/// The thesis's findings checked on one map (`method`: `deep`, `kernel` or `sim`).
pub(super) fn findings(map: &HeatMap, units: &[String], method: &str, label: &str) -> Result<Vec<Check>> {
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
pub(super) fn switch_checks(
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
pub(super) fn scores(shap: &HeatMap, sim: &HeatMap, units: &[String], method: &str, label: &str) -> Result<Vec<Row>> {
    let a = heat_map_agreement(shap, sim)?;
    let (p, s) = (Relations::new(shap, units).present(), Relations::new(sim, units).present());
    let tp = p.iter().zip(&s).filter(|(a, b)| **a && **b).count() as f64;
    let (np, ns) = (p.iter().filter(|v| **v).count() as f64, s.iter().filter(|v| **v).count() as f64);
    let precision = if np > 0.0 { tp / np } else { 0.0 };
    let recall = if ns > 0.0 { tp / ns } else { 0.0 };
    let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    let row = |k: &str, what: &str, v: f64| {
        Row::new(&format!("vs_sim.{method}.{k}"), &format!("{label} vs simulator: {what}"), v).higher_is_better()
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
pub(super) fn disagreements(shap: &HeatMap, sim: &HeatMap, units: &[String]) -> Vec<String> {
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

pub(super) fn explain_rows(e: &ExplainResults) -> Vec<Row> {
    let a = &e.agreement;
    vec![
        Row::new(
            "shap.deep.wall_s",
            &format!("DeepSHAP wall time, {} rows x {} background", e.rows.len(), e.background_rows),
            e.deep_wall_s,
        )
        .unit("s")
        .thesis(&format!("{THESIS}.deepshap_seconds")),
        Row::new(
            "shap.kernel.wall_s",
            &format!(
                "KernelSHAP wall time, {} rows x {} background (thesis: 200 rows)",
                e.kernel_rows, e.kernel_background_rows
            ),
            e.kernel_wall_s,
        )
        .unit("s")
        .thesis(&format!("{THESIS}.kernelshap_seconds")),
        Row::new("shap.deep.efficiency_gap", "DeepSHAP largest efficiency gap", e.deep_efficiency_gap)
            .unit("output units"),
        Row::new("shap.agreement.spearman", "DeepSHAP vs KernelSHAP heat maps: Spearman", a.spearman)
            .higher_is_better(),
        Row::new("shap.agreement.pearson", "DeepSHAP vs KernelSHAP heat maps: Pearson", a.pearson).higher_is_better(),
        Row::new("shap.agreement.max_abs_diff", "DeepSHAP vs KernelSHAP: largest cell difference", a.max_abs_diff)
            .unit("output units"),
        Row::new(
            "shap.agreement.max_rel_diff",
            "DeepSHAP vs KernelSHAP: largest cell difference / max",
            a.max_rel_diff,
        ),
    ]
}

/// Mean training wall time of one model over the folds (s).
pub(super) fn mean_train_s(cv: &CvReport) -> f64 {
    cv.training.iter().map(|r| r.wall_s).sum::<f64>() / cv.training.len().max(1) as f64
}

/// The state reduction beside the full models: metrics rows, and the report's table (head, full,
/// reduced) as Markdown.
pub(super) fn reduction_rows(results: &Results, data: &Transitions) -> Result<(Vec<Row>, String)> {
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
                rows.push(Row::new(&key, &format!("reduced FM {} MAE", g.name), m).spread(sd).unit(&g.unit));
                format!("{}{}", cell((m, sd)), of_columns(g.len(), group.len()))
            }
            None => "dropped".into(),
        };
        line(&format!("FM {} MAE", group.name), full, reduced, &group.unit);
    }
    let action_len = |layout: &Layout, name: &str| layout.action_group(name).map_or(0, Group::len);
    for (head, key, unit) in [(JOINTS, "joints.mae_rad", "rad"), (MAGNET, "magnet.mae", "1")] {
        let (m, sd) = over_folds(&r.im, head)?;
        rows.push(Row::new(&format!("reduced.im.{key}"), &format!("reduced IM {head} MAE"), m).spread(sd).unit(unit));
        let cols = of_columns(action_len(&r.layout, head), action_len(&data.layout, head));
        line(&format!("IM {head} MAE"), cell(over_folds(full_im, head)?), format!("{}{cols}", cell((m, sd))), unit);
    }
    let counts = [
        ("fm.params", "FM parameters", r.full_fm_params, r.fm_params),
        ("im.params", "IM parameters", r.full_im_params, r.im_params),
    ];
    for (key, label, full, reduced) in counts {
        rows.push(Row::new(key, label, full as f64));
        rows.push(Row::new(&format!("reduced.{key}"), &format!("reduced {label}"), reduced as f64));
        line(label, full.to_string(), reduced.to_string(), "1");
    }
    let times = [
        ("fm.train_s", "FM training, one fold", mean_train_s(full_fm), mean_train_s(&r.fm)),
        ("im.train_s", "IM training, one fold", mean_train_s(full_im), mean_train_s(&r.im)),
    ];
    for (key, label, full, reduced) in times {
        rows.push(Row::new(key, &format!("{label} (mean)"), full).unit("s"));
        rows.push(Row::new(&format!("reduced.{key}"), &format!("reduced {label} (mean)"), reduced).unit("s"));
        line(&format!("{label} (mean)"), crate::report::format_value(full), crate::report::format_value(reduced), "s");
    }
    rows.push(Row::new("reduced.dropped_columns", "columns dropped", r.dropped.len() as f64));
    Ok((rows, table))
}

/// A cell's verdict by the threshold rule, from its share of its map's scale.
pub(super) fn verdict(share: f64) -> &'static str {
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
pub(super) fn relations_json(e: &ExplainResults, iv: &InterventionResults, units: &[String]) -> Result<String> {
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
pub(super) fn relation_graph(figures: &Path, deep: &HeatMap, sim: &HeatMap, units: &[String]) -> Result<()> {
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
