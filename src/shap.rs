//! The forward model explained: the models crate's dense-chain export handed to the explain
//! crate's DeepSHAP, with the export's linear part attributed exactly.
//!
//! A [`DenseChainExport`] predicts `layers(x) + linear · x`. DeepSHAP explains `layers`; the linear
//! part's Shapley values are exact and need no approximation: `linear[o][i] · (x_i - mean_bg_i)`.
//! Their sum is the attribution of the whole model, which satisfies efficiency against the whole
//! model's prediction and base value.

use anyhow::{Context, Result, ensure};
use causarm_explain::{
    Activation, Attributions, DeepExplainer, DenseChain, DenseLayer, KernelExplainer, KernelOptions, Matrix,
};
use causarm_models::{DenseChainExport, DenseLayerExport};

fn activation(a: causarm_models::Activation) -> Activation {
    match a {
        causarm_models::Activation::Identity => Activation::Identity,
        causarm_models::Activation::Relu => Activation::Relu,
        causarm_models::Activation::Tanh => Activation::Tanh,
        causarm_models::Activation::Sigmoid => Activation::Sigmoid,
    }
}

fn layer(l: &DenseLayerExport) -> Result<DenseLayer> {
    Ok(DenseLayer::from_f32(l.inputs, l.outputs, &l.weights, &l.bias, activation(l.activation))?)
}

/// The export's nonlinear layers as the explain crate's chain (its `linear` part left out).
pub fn dense_chain(export: &DenseChainExport) -> Result<DenseChain> {
    let layers = export.layers.iter().map(layer).collect::<Result<Vec<_>>>()?;
    DenseChain::new(layers).context("the exported layers do not chain")
}

/// DeepSHAP attributions of the whole exported model (`layers` by DeepLIFT's rescale rule averaged
/// over `background`, plus the exact values of `linear`) for each row of `rows`, in raw input
/// units: `[rows x inputs x outputs]`, with base values and predictions of the whole model.
pub fn deep_shap(export: &DenseChainExport, rows: &Matrix, background: &Matrix) -> Result<Attributions> {
    let chain = dense_chain(export)?;
    let deep = DeepExplainer::new(&chain, background)?.explain(rows)?;
    with_linear(export, deep, rows, background)
}

/// KernelSHAP attributions of the whole exported model: `layers` by KernelSHAP (in `f32`, as the
/// trained model computes) against `background`, plus the exact values of `linear`. Shapley values
/// are linear in the model, so the sum is the whole model's attribution.
pub fn kernel_shap(
    export: &DenseChainExport,
    rows: &Matrix,
    background: &Matrix,
    options: &KernelOptions,
) -> Result<Attributions> {
    let chain = dense_chain(export)?.to_f32();
    let kernel = KernelExplainer::new(&chain, background)?.explain(rows, options)?;
    with_linear(export, kernel, rows, background)
}

/// Adds the exact Shapley values of the export's linear part (against the mean of `background`)
/// to attributions of its layers, and the linear part to their predictions and base values.
fn with_linear(
    export: &DenseChainExport,
    layers: Attributions,
    rows: &Matrix,
    background: &Matrix,
) -> Result<Attributions> {
    let Some(linear) = &export.linear else { return Ok(layers) };
    let (n, ni, no) = (layers.rows(), layers.inputs(), layers.outputs());
    ensure!(
        linear.inputs == ni && linear.outputs == no,
        "the export's linear part is {} x {}, its layers {no} x {ni}",
        linear.outputs,
        linear.inputs
    );
    let w = |o: usize, i: usize| f64::from(linear.weights[o * ni + i]);
    let mean: Vec<f64> = (0..ni).map(|i| background.column(i).iter().sum::<f64>() / background.rows() as f64).collect();
    let mut values = layers.as_slice().to_vec();
    let mut predictions = layers.predictions().to_vec();
    for r in 0..n {
        let x = rows.row(r);
        for i in 0..ni {
            for o in 0..no {
                values[(r * ni + i) * no + o] += w(o, i) * (x[i] - mean[i]);
            }
        }
        for o in 0..no {
            predictions[r * no + o] += (0..ni).map(|i| w(o, i) * x[i]).sum::<f64>();
        }
    }
    let base: Vec<f64> =
        (0..no).map(|o| layers.base_values()[o] + (0..ni).map(|i| w(o, i) * mean[i]).sum::<f64>()).collect();
    Ok(Attributions::new(n, ni, no, values, base, predictions)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use causarm_dataset::{Matrix as FMatrix, Transitions};
    use causarm_layout::Layout;
    use causarm_models::{FmConfig, ForwardModel, TrainConfig, default_device};
    use rand::{Rng, SeedableRng};

    fn data(n: usize) -> Transitions {
        let layout = Layout::experiment_1();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut m = |cols: usize| {
            FMatrix::new(n, cols, (0..n * cols).map(|_| rng.random_range(-1.0..1.0f32)).collect()).unwrap()
        };
        let (states, actions) = (m(11), m(8));
        // A world in which the effector moves with the first two actions, nonlinearly.
        let next: Vec<f32> = (0..n)
            .flat_map(|r| {
                let (s, a) = (states.row(r), actions.row(r));
                let mut out: Vec<f32> = (0..8).map(|j| s[j] + a[j]).collect();
                out.extend([s[8] + (a[0] * 2.0).tanh(), s[9] + a[1] * a[1], s[10]]);
                out
            })
            .collect();
        Transitions {
            layout,
            next_states: FMatrix::new(n, 11, next).unwrap(),
            states,
            actions,
            episode: (0..n as u64).map(|i| i / 50).collect(),
            step: (0..n as u32).map(|i| i % 50).collect(),
        }
    }

    #[test]
    fn attributions_of_the_whole_fm_add_up_to_its_predictions() {
        let d = data(400);
        let train = TrainConfig { epochs: 3, batch_size: 64, ..TrainConfig::default() };
        let (fm, _) = ForwardModel::train(&d, &FmConfig::default(), &train, &default_device(), &|_, _| {}).unwrap();
        let export = fm.export_dense_chain();
        assert!(export.linear.is_some(), "the default FM has a linear part");
        let inputs = |r: std::ops::Range<usize>| {
            let rows: Vec<Vec<f64>> =
                r.map(|i| d.states.row(i).iter().chain(d.actions.row(i)).map(|&v| f64::from(v)).collect()).collect();
            Matrix::from_rows(&rows).unwrap()
        };
        let (rows, background) = (inputs(0..20), inputs(100..200));
        let phi = deep_shap(&export, &rows, &background).unwrap();
        assert!(phi.efficiency_gap() < 1e-9, "efficiency gap {}", phi.efficiency_gap());
        // The predictions are the Burn model's (angles unwrapped: these stay inside [-pi, pi]).
        let burn = fm.predict_rows(&d.states.as_slice()[..20 * 11], &d.actions.as_slice()[..20 * 8]).unwrap();
        let worst = burn.iter().zip(phi.predictions()).map(|(&b, &p)| (f64::from(b) - p).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-4, "DeepSHAP's predictions differ from the model's by {worst}");
        // The joints' next value is s + a: theta_0(t+1) owes most to theta_0(t) and a_0.
        let heat = phi.mean_abs();
        let top = (0..19).max_by(|&a, &b| heat.get(a, 0).total_cmp(&heat.get(b, 0))).unwrap();
        assert!(top == 0 || top == 11, "theta_0(t+1) is explained most by input {top}");
        // Without the linear part, efficiency fails by the linear part's share.
        let layers_only =
            DeepExplainer::new(&dense_chain(&export).unwrap(), &background).unwrap().explain(&rows).unwrap();
        assert!(layers_only.predictions() != phi.predictions());
    }
}
