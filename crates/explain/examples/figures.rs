//! Writes the thesis's three SHAP figures for a randomly initialised forward model shaped like
//! experiment 2's (31 inputs, seven heads, 23 outputs):
//!
//! `cargo run --release -p causarm-explain --example figures -- [OUT_DIR]`
//!
//! Fig. 5.4 (`heat_map_full.{png,svg}`), Fig. 5.2 (`heat_map_actions.{png,svg}`, the action rows
//! with their own colour scale) and Fig. 5.5 (`dependence.{png,svg}`), and prints DeepSHAP's
//! agreement with KernelSHAP on the same rows.

use causarm_explain::{
    Activation, Attributions, DeepExplainer, DenseChain, DenseLayer, FeatureNames, HeatMap, KernelExplainer,
    KernelOptions, Matrix, heat_map_agreement,
};
use causarm_plot::{
    DependencePanel, DependenceStyle, HeatMapData, HeatMapStyle, write_dependence_grid, write_heat_map,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn layer(rng: &mut ChaCha8Rng, inputs: usize, outputs: usize, act: Activation) -> DenseLayer {
    let a = (6.0 / (inputs + outputs) as f64).sqrt();
    let w = (0..inputs * outputs).map(|_| rng.random_range(-a..a)).collect();
    DenseLayer::new(inputs, outputs, w, vec![0.0; outputs], act).expect("layer")
}

/// A heat map's cells and names as the plotting crate takes them.
fn heat_data(map: &HeatMap) -> Result<HeatMapData<'_>, causarm_plot::PlotError> {
    HeatMapData::new(map.as_slice(), map.names().inputs(), map.names().outputs())
}

/// One dependence panel: the values of input `i` against its contributions to output `j`.
fn panel(
    phi: &Attributions,
    rows: &Matrix,
    names: &FeatureNames,
    (i, j): (usize, usize),
) -> Result<DependencePanel, causarm_explain::ExplainError> {
    let stats = phi.dependence(rows, i, j)?;
    Ok(DependencePanel {
        input: names.inputs()[i].clone(),
        output: names.outputs()[j].clone(),
        points: rows.column(i).into_iter().zip(phi.contributions(i, j)?).collect(),
        pearson: stats.pearson,
        spearman: stats.spearman,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "target/explain-figures".into()));
    let state: Vec<String> = ["obj_x", "obj_y", "obj_z", "obj_rx", "obj_ry", "obj_rz", "obj_r", "obj_g", "obj_b"]
        .iter()
        .map(|s| s.to_string())
        .chain((0..7).map(|k| format!("theta_{k}")))
        .chain(["ef_x", "ef_y", "ef_z", "ef_rx", "ef_ry", "ef_rz", "mgt"].iter().map(|s| s.to_string()))
        .collect();
    let actions: Vec<String> = (0..7).map(|k| format!("a_{k}")).chain(["a_mgt".to_string()]).collect();
    let inputs: Vec<String> = state.iter().chain(&actions).cloned().collect();
    let names = FeatureNames::new(inputs.clone(), state.clone());

    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let trunk = vec![layer(&mut rng, 31, 50, Activation::Tanh)];
    let heads = [3, 3, 3, 7, 3, 3, 1]
        .iter()
        .map(|&k| vec![layer(&mut rng, 50, 20, Activation::Tanh), layer(&mut rng, 20, k, Activation::Identity)])
        .collect();
    let model = DenseChain::trunk_with_heads(trunk, heads)?;
    let data = Matrix::new(1200, 31, (0..1200 * 31).map(|_| rng.random_range(-1.0..1.0)).collect())?;
    let rows = data.select_rows(&(0..200).collect::<Vec<_>>())?;
    let background = data.select_rows(&(200..1200).collect::<Vec<_>>())?.sample_rows(100, 9);

    let deep = DeepExplainer::new(&model, &background)?.explain(&rows)?;
    let full = deep.mean_abs().with_names(names.clone())?;
    let actions_map = full.crop_inputs(23..31)?;
    for ext in ["png", "svg"] {
        write_heat_map(
            &heat_data(&full)?,
            out.join(format!("heat_map_full.{ext}")),
            &HeatMapStyle { title: "DeepSHAP: mean |contribution| of every input".into(), ..Default::default() },
        )?;
        write_heat_map(
            &heat_data(&actions_map)?,
            out.join(format!("heat_map_actions.{ext}")),
            &HeatMapStyle {
                title: "DeepSHAP: actions only".into(),
                input_axis: "action (t)".into(),
                cell_size: 34,
                ..Default::default()
            },
        )?;
    }
    let idx = |n: &str, list: &[String]| list.iter().position(|s| s == n).expect("name");
    let pairs = [
        (idx("a_0", &inputs), idx("theta_0", &state)),
        (idx("a_0", &inputs), idx("obj_x", &state)),
        (idx("a_mgt", &inputs), idx("obj_z", &state)),
        (idx("a_2", &inputs), idx("obj_b", &state)),
    ];
    let panels = pairs.iter().map(|&p| panel(&deep, &rows, &names, p)).collect::<Result<Vec<_>, _>>()?;
    for ext in ["png", "svg"] {
        write_dependence_grid(
            &panels,
            out.join(format!("dependence.{ext}")),
            &DependenceStyle { title: "Value vs contribution (DeepSHAP)".into(), columns: 2, ..Default::default() },
        )?;
    }
    for &(i, j) in &pairs {
        let s = deep.dependence(&rows, i, j)?;
        println!(
            "{} -> {}: Pearson {:.3}, Spearman {:.3}, mean |phi| {:.4}",
            inputs[i], state[j], s.pearson, s.spearman, s.mean_abs
        );
    }
    let kernel = KernelExplainer::new(&model.to_f32(), &background)?.explain(&rows, &KernelOptions::default())?;
    let a = heat_map_agreement(&deep.mean_abs(), &kernel.mean_abs())?;
    println!(
        "DeepSHAP vs KernelSHAP: heat-map Spearman {:.4}, max |cell diff| {:.2e} ({:.1}% of the largest cell), max |phi diff| {:.2e}",
        a.spearman,
        a.max_abs_diff,
        100.0 * a.max_rel_diff,
        deep.max_abs_diff(&kernel)?
    );
    println!("figures in {}", out.display());
    Ok(())
}
