//! State reduction (experiment 2, item 5): a layout without the features that SHAP and the
//! interventions both call unrelated, the data projected onto it, and the columns to drop chosen
//! from the maps by the threshold rule.
//!
//! The reduced layout is a plain [`Layout`]: the dataset writes and reads it, the models train on
//! it, and their checkpoints carry it (a checkpoint of the full layout is refused for it, and the
//! other way round).

use anyhow::{Context, Result, ensure};
use causarm_dataset::{Episode, Matrix, Transitions};
use causarm_layout::{Group, Layout};

/// `layout` without the columns named in `drop` (state, action or command columns); a group left
/// with no column is removed. A name the layout does not have is an error naming it.
pub fn reduced_layout(layout: &Layout, drop: &[String]) -> Result<Layout> {
    let all: Vec<&str> = layout
        .state
        .iter()
        .chain(&layout.action)
        .chain(&layout.command)
        .flat_map(|g| &g.columns)
        .map(String::as_str)
        .collect();
    for d in drop {
        ensure!(all.contains(&d.as_str()), "the layout has no column `{d}` to drop (it has: {})", all.join(", "));
    }
    let keep = |groups: &[Group]| -> Vec<Group> {
        groups
            .iter()
            .map(|g| Group { columns: g.columns.iter().filter(|c| !drop.contains(c)).cloned().collect(), ..g.clone() })
            .filter(|g| !g.is_empty())
            .collect()
    };
    let reduced = Layout { state: keep(&layout.state), action: keep(&layout.action), command: keep(&layout.command) };
    reduced.validate().context("the reduced layout")?;
    Ok(reduced)
}

/// Where each of `to`'s columns is among `from`'s.
fn positions(from: &[&str], to: &[&str], part: &str) -> Result<Vec<usize>> {
    to.iter()
        .map(|c| from.iter().position(|f| f == c).with_context(|| format!("the data have no {part} column `{c}`")))
        .collect()
}

/// The columns `keep` of every `width`-wide row of `values`.
fn pick<T: Copy>(values: &[T], width: usize, keep: &[usize]) -> Vec<T> {
    values.chunks_exact(width.max(1)).flat_map(|row| keep.iter().map(move |&k| row[k])).collect()
}

/// The transitions with only `to`'s columns (rows, episodes and steps unchanged).
pub fn project(data: &Transitions, to: &Layout) -> Result<Transitions> {
    let (from, n) = (&data.layout, data.len());
    let s = positions(&from.state_columns(), &to.state_columns(), "state")?;
    let a = positions(&from.action_columns(), &to.action_columns(), "action")?;
    let m = |x: &Matrix, keep: &[usize]| Matrix::new(n, keep.len(), pick(x.as_slice(), x.cols(), keep));
    Ok(Transitions {
        layout: to.clone(),
        states: m(&data.states, &s)?,
        actions: m(&data.actions, &a)?,
        next_states: m(&data.next_states, &s)?,
        episode: data.episode.clone(),
        step: data.step.clone(),
    })
}

/// An episode as stored under `from`, with only `to`'s columns (to write it under `to`).
pub fn project_episode(episode: &Episode, from: &Layout, to: &Layout) -> Result<Episode> {
    let s = positions(&from.state_columns(), &to.state_columns(), "state")?;
    let a = positions(&from.action_columns(), &to.action_columns(), "action")?;
    let c = positions(&from.command_columns(), &to.command_columns(), "command")?;
    Ok(Episode {
        id: episode.id,
        states: pick(&episode.states, from.state_dim(), &s),
        actions: pick(&episode.actions, from.action_dim(), &a),
        commands: pick(&episode.commands, from.command_dim(), &c),
    })
}

/// The thesis's unrelated features (Section 5.2): the object's colour, theta_6 and a_6.
const THESIS_UNRELATED: [&str; 5] = ["obj_r", "obj_g", "obj_b", "theta_6", "a_6"];

/// The columns to drop, each with why, by the threshold rule ([`super::relations::NONE_SHARE`] of a
/// map's scale in the output's unit, [`super::relations::unit_scales`]):
/// * `both`: an action whose every cell is below it in DeepSHAP's action crop and in the
///   interventional map, or a state feature that no action moves in either map and that, as an
///   input, informs no other output (its row of DeepSHAP's full map, but for its own next value);
/// * `simulator`: one of the thesis's unrelated features ([`THESIS_UNRELATED`]) that the
///   simulator calls unrelated (no action moves it; for an action, it moves nothing) while SHAP
///   does not: the simulator is the ground truth.
///
/// A dropped action's command column goes with it.
pub(super) fn unrelated_columns(
    layout: &Layout,
    explain: &super::results::ExplainResults,
    interventions: &super::results::InterventionResults,
) -> Result<Vec<(String, String)>> {
    let (states, actions) = (layout.state_columns(), layout.action_columns());
    let (no, na) = (states.len(), actions.len());
    ensure!(
        explain.inputs.iter().map(String::as_str).eq(states.iter().chain(&actions).copied())
            && explain.outputs.len() == no
            && interventions.map.len() >= na * no,
        "explain.json and interventions.json do not follow the data's layout; delete them to redo those stages"
    );
    let (full, crop, sim) = (&explain.deep[..], &explain.deep[no * no..], &interventions.map[..na * no]);
    // The threshold rule of the report: shares of each map's scale in the output's unit.
    let units = super::relations::output_units(layout);
    let scales = |map: &[f64], inputs: usize| super::relations::unit_scales(map, 0..inputs, &units);
    let (full_scale, crop_scale, sim_scale) = (scales(full, no + na), scales(crop, na), scales(sim, na));
    let none = |v: f64, of: f64| super::relations::share_of(v, of) < super::relations::NONE_SHARE;
    let sim_none = |a: usize, o: usize| none(sim[a * no + o], sim_scale[o]);
    let shap_none = |a: usize, o: usize| none(crop[a * no + o], crop_scale[o]);
    let verdict = |name: &str, by_sim: bool, by_shap: bool| match (by_sim, by_shap) {
        (true, true) => Some("both".to_string()),
        (true, false) if THESIS_UNRELATED.contains(&name) => Some("simulator".to_string()),
        _ => None,
    };
    let commands = layout.command_columns();
    let mut drop = Vec::new();
    for (a, name) in actions.iter().enumerate() {
        let by_sim = (0..no).all(|o| sim_none(a, o));
        if let Some(why) = verdict(name, by_sim, (0..no).all(|o| shap_none(a, o))) {
            drop.push((name.to_string(), why));
            let command = format!("cmd_{}", name.trim_start_matches("a_"));
            if commands.contains(&command.as_str()) {
                drop.push((command, format!("goes with {name}")));
            }
        }
    }
    for (s, name) in states.iter().enumerate() {
        let informs_nothing = (0..no).filter(|&o| o != s).all(|o| none(full[s * no + o], full_scale[o]));
        let by_shap = informs_nothing && (0..na).all(|a| shap_none(a, s));
        if let Some(why) = verdict(name, (0..na).all(|a| sim_none(a, s)), by_shap) {
            drop.push((name.to_string(), why));
        }
    }
    Ok(drop)
}
