//! Experiment 2's figures of knowledge extraction, drawn from the attributions.

use super::relations::{action_inputs, index};
use super::stages::{SHAP_INPUTS, read_npy_f64};
use crate::pipeline::RunDir;
use anyhow::{Context as _, Result, bail, ensure};
use causarm_explain::{Attributions, FeatureNames, HeatMap, Matrix};
use causarm_plot::{
    DependencePanel, DependenceStyle, HeatMapData, HeatMapStyle, write_dependence_grid, write_heat_map,
};
use std::path::Path;

/// The thesis's four value-vs-contribution pairs (Fig. 5.5), by column name.
const THESIS_PAIRS: [(&str, &str); 4] =
    [("a_0", "theta_0_next"), ("a_0", "obj_x_next"), ("a_2", "obj_b_next"), ("a_mgt", "obj_z_next")];

/// Writes a figure as PNG and SVG.
pub(super) fn both(figures: &Path, stem: &str, write: impl Fn(&Path) -> Result<()>) -> Result<()> {
    for ext in ["png", "svg"] {
        write(&figures.join(format!("{stem}.{ext}")))?;
    }
    Ok(())
}

/// A heat map, as PNG and SVG.
pub(super) fn heat(figures: &Path, stem: &str, map: &HeatMap, title: &str, bar: &str) -> Result<()> {
    let style = HeatMapStyle { title: title.into(), colour_bar_label: bar.into(), ..HeatMapStyle::default() };
    let data = HeatMapData::new(map.as_slice(), map.names().inputs(), map.names().outputs())?;
    both(figures, stem, |p| Ok(write_heat_map(&data, p, &style)?))
}

/// The dependence panels of `pairs` (input, output): each input's values in `x` against its
/// contributions in `deep`, with their correlations.
fn dependence_panels(
    deep: &Attributions,
    x: &Matrix,
    pairs: &[(usize, usize)],
    names: &FeatureNames,
) -> Result<Vec<DependencePanel>> {
    ensure!(
        (names.inputs().len(), names.outputs().len()) == (deep.inputs(), deep.outputs()),
        "{} input and {} output names for attributions of {} inputs and {} outputs",
        names.inputs().len(),
        names.outputs().len(),
        deep.inputs(),
        deep.outputs()
    );
    pairs
        .iter()
        .map(|&(i, j)| {
            let stats = deep.dependence(x, i, j)?;
            Ok(DependencePanel {
                input: names.inputs()[i].clone(),
                output: names.outputs()[j].clone(),
                points: x.column(i).into_iter().zip(deep.contributions(i, j)?).collect(),
                pearson: stats.pearson,
                spearman: stats.spearman,
            })
        })
        .collect()
}

/// The figures of knowledge extraction, drawn from the files the explanation stage saved
/// (`models/shap_deep.npy`, its labels, `models/shap_inputs.npy`).
pub(super) fn explanation_figures_of(run: &RunDir) -> Result<()> {
    let models = run.models()?;
    let (shape, values) = read_npy_f64(&models.join("shap_deep.npy"))?;
    let labels_path = models.join("shap_deep.labels.json");
    let labels: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&labels_path).with_context(|| format!("cannot read {}", labels_path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", labels_path.display()))?;
    let floats = |key: &str| -> Result<Vec<f64>> {
        labels[key].as_array().and_then(|a| a.iter().map(serde_json::Value::as_f64).collect()).with_context(|| {
            format!("{} has no `{key}` numbers; delete models/explain.json to redo it", labels_path.display())
        })
    };
    let strings = |key: &str| -> Result<Vec<String>> {
        labels[key]
            .as_array()
            .and_then(|a| a.iter().map(|v| v.as_str().map(str::to_owned)).collect())
            .with_context(|| format!("{} has no `{key}` names", labels_path.display()))
    };
    let [rows, inputs, outputs] = shape[..] else { bail!("models/shap_deep.npy is not [rows, inputs, outputs]") };
    let deep = Attributions::new(rows, inputs, outputs, values, floats("base_values")?, floats("predictions")?)?;
    let (xshape, xvalues) = read_npy_f64(&models.join(SHAP_INPUTS))?;
    ensure!(xshape == [rows, inputs], "models/{SHAP_INPUTS} does not match models/shap_deep.npy");
    let x = Matrix::new(rows, inputs, xvalues)?;
    let names = FeatureNames::new(strings("inputs")?, strings("outputs")?);
    explanation_figures(&run.figures()?, &deep, &x, &names)
}

/// The figures of knowledge extraction: the full heat map (Fig. 5.4), its action crop (Fig. 5.2),
/// the thesis's four dependence plots (Fig. 5.5) and one grid per action over every output
/// (Appendix A).
fn explanation_figures(figures: &Path, deep: &Attributions, x: &Matrix, names: &FeatureNames) -> Result<()> {
    let (inputs, outputs) = (names.inputs(), names.outputs());
    let full = deep.mean_abs().with_names(names.clone())?;
    heat(figures, "shap_heat_map", &full, "DeepSHAP: mean |phi| of s(t), a(t) on s(t+1)", "mean |SHAP value|")?;
    let actions = action_inputs(inputs, outputs);
    let crop = full.crop_inputs(actions.clone())?;
    heat(figures, "shap_actions", &crop, "DeepSHAP: actions a(t) on s(t+1)", "mean |SHAP value|")?;
    let pairs =
        THESIS_PAIRS.iter().map(|(i, o)| Ok((index(inputs, i)?, index(outputs, o)?))).collect::<Result<Vec<_>>>()?;
    let style =
        DependenceStyle { title: "Fig. 5.5: value against contribution".into(), columns: 2, ..Default::default() };
    let panels = dependence_panels(deep, x, &pairs, names)?;
    both(figures, "shap_dependence_thesis", |p| Ok(write_dependence_grid(&panels, p, &style)?))?;
    for a in actions {
        let pairs: Vec<(usize, usize)> = (0..outputs.len()).map(|o| (a, o)).collect();
        let style = DependenceStyle {
            title: format!("{}: value against contribution", inputs[a]),
            columns: 6,
            ..Default::default()
        };
        let panels = dependence_panels(deep, x, &pairs, names)?;
        both(figures, &format!("shap_dependence_{}", inputs[a]), |p| Ok(write_dependence_grid(&panels, p, &style)?))?;
    }
    Ok(())
}
