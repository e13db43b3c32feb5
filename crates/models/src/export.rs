//! A model as plain dense layers, for crates that must not depend on Burn (the explainers).

use crate::config::Activation;
use crate::error::{ModelError, Result};
use crate::net::{HostLinear, host_linear};
use crate::regressor::Regressor;
use serde::{Deserialize, Serialize};

/// One dense layer `a = f(W x + b)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DenseLayerExport {
    /// Number of inputs.
    pub inputs: usize,
    /// Number of outputs.
    pub outputs: usize,
    /// `outputs x inputs`, row-major (PyTorch's `nn.Linear.weight` layout: row `o` feeds output `o`).
    pub weights: Vec<f32>,
    /// `outputs` biases.
    pub bias: Vec<f32>,
    /// The nonlinearity after the affine map.
    pub activation: Activation,
}

impl DenseLayerExport {
    /// `f(W x + b)` in `f64`.
    pub fn forward(&self, x: &[f64]) -> Vec<f64> {
        (0..self.outputs)
            .map(|o| {
                let row = &self.weights[o * self.inputs..(o + 1) * self.inputs];
                let z = row.iter().zip(x).map(|(&w, &v)| w as f64 * v).sum::<f64>() + self.bias[o] as f64;
                self.activation.apply(z)
            })
            .collect()
    }
}

/// A model as a chain of dense layers on its raw (physical-unit) inputs, plus a linear map of the
/// inputs added to the chain's output:
///
/// `prediction(x) = layers(x) + linear · x` (with `linear` absent, `prediction(x) = layers(x)`).
///
/// * The input standardisation is folded into the first layer, the output de-standardisation into
///   the last, so `layers` map raw inputs to physical-unit outputs.
/// * A trunk with several heads becomes one chain: the heads' first layers are stacked (each reads
///   the whole trunk output) and their later layers are block-diagonal. Outputs are the heads'
///   outputs concatenated, in layout order.
/// * `linear` (`outputs x inputs`, no bias, identity activation) holds what bypasses the
///   nonlinear layers: the identity from `s(t)` to `s(t+1)` of a model that predicts the change of
///   state ([`crate::FmConfig::predict_delta`]: `layers` then compute the change), and the heads'
///   learned linear bypasses ([`crate::FmConfig::linear_skip`]), both already de-standardised. It is
///   linear, so its Shapley values are exact: `linear[o][i] * (x_i - reference_i)`.
/// * [`DenseChainExport::forward`] evaluates the whole; [`DenseChainExport::forward_layers`] the
///   chain alone.
/// * Angles are not wrapped here (the model wraps predicted angles to [-pi, pi]); compare angles
///   through [`causarm_layout::wrap_angle`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DenseChainExport {
    /// The input columns, e.g. `[s(t), a(t)]` column names.
    pub input_columns: Vec<String>,
    /// The output columns (`theta_0_next`, ...).
    pub output_columns: Vec<String>,
    /// The layers, first to last.
    pub layers: Vec<DenseLayerExport>,
    /// The linear map of the raw inputs added to the last layer's output, if any.
    pub linear: Option<DenseLayerExport>,
}

impl DenseChainExport {
    pub(crate) fn from_regressor(reg: &Regressor) -> Self {
        let meta = &reg.meta;
        let act = reg.network.activation;
        // Row-major out x in, in f64 while folding.
        struct L {
            i: usize,
            o: usize,
            w: Vec<f64>,
            b: Vec<f64>,
            act: Activation,
        }
        let from_host = |h: &HostLinear, act: Activation| {
            let mut w = vec![0.0; h.inputs * h.outputs];
            for i in 0..h.inputs {
                for o in 0..h.outputs {
                    w[o * h.inputs + i] = h.weights_in_major[i * h.outputs + o] as f64;
                }
            }
            L { i: h.inputs, o: h.outputs, w, b: h.bias.iter().map(|&v| v as f64).collect(), act }
        };
        let mut layers: Vec<L> = reg.net.trunk.iter().map(|l| from_host(&host_linear(l), act)).collect();
        let depth = reg.network.head_hidden.len() + 1;
        for k in 0..depth {
            let act_k = if k + 1 == depth { Activation::Identity } else { act };
            let parts: Vec<L> = reg.net.heads.iter().map(|h| from_host(&host_linear(&h.layers[k]), act_k)).collect();
            let o: usize = parts.iter().map(|p| p.o).sum();
            let i = if k == 0 { parts[0].i } else { parts.iter().map(|p| p.i).sum() };
            let mut w = vec![0.0; o * i];
            let mut b = Vec::with_capacity(o);
            let (mut row, mut col) = (0, 0);
            for p in &parts {
                for r in 0..p.o {
                    let dst = (row + r) * i + if k == 0 { 0 } else { col };
                    w[dst..dst + p.i].copy_from_slice(&p.w[r * p.i..(r + 1) * p.i]);
                }
                b.extend_from_slice(&p.b);
                row += p.o;
                col += p.i;
            }
            layers.push(L { i, o, w, b, act: act_k });
        }
        // Fold the input standardisation into the first layer: W (x - m) / s + b.
        let (m, s) = (&meta.input_norm.mean, &meta.input_norm.std);
        let first = &mut layers[0];
        for o in 0..first.o {
            let mut shift = 0.0;
            for i in 0..first.i {
                let w = first.w[o * first.i + i] / s[i];
                first.w[o * first.i + i] = w;
                shift += w * m[i];
            }
            first.b[o] -= shift;
        }
        // Fold the output de-standardisation into the last layer: y * s + m.
        let (m, s) = (&meta.target_norm.mean, &meta.target_norm.std);
        let last = layers.last_mut().expect("at least the output layer");
        for o in 0..last.o {
            for i in 0..last.i {
                last.w[o * last.i + i] *= s[o];
            }
            last.b[o] = last.b[o] * s[o] + m[o];
        }
        // The linear part: the heads' bypasses, de-standardised, plus the identity residual.
        let (din, dout) = (meta.inputs(), meta.outputs());
        let mut lin = vec![0.0f64; dout * din];
        let mut any = false;
        let mut row = 0;
        for h in &reg.net.heads {
            let size = h.layers.last().map_or(0, |l| host_linear(l).outputs);
            if let Some(skip) = &h.skip {
                any = true;
                let hl = host_linear(skip);
                for o in 0..size {
                    for i in 0..din {
                        lin[(row + o) * din + i] = hl.weights_in_major[i * size + o] as f64;
                    }
                }
            }
            row += size;
        }
        if any {
            // Normalised: y_n += L (x - m_in) / s_in; physical: y += s_out * L (x - m_in) / s_in.
            let last = layers.last_mut().expect("output layer");
            let (m_in, s_in, s_out) = (&meta.input_norm.mean, &meta.input_norm.std, &meta.target_norm.std);
            for o in 0..dout {
                let mut shift = 0.0;
                for i in 0..din {
                    let w = lin[o * din + i] * s_out[o] / s_in[i];
                    lin[o * din + i] = w;
                    shift += w * m_in[i];
                }
                last.b[o] -= shift;
            }
        }
        for (o, s) in meta.skip.iter().enumerate() {
            if let Some(i) = s {
                any = true;
                lin[o * din + i] += 1.0;
            }
        }
        let linear = any.then(|| DenseLayerExport {
            inputs: din,
            outputs: dout,
            weights: lin.into_iter().map(|v| v as f32).collect(),
            bias: vec![0.0; dout],
            activation: Activation::Identity,
        });
        DenseChainExport {
            linear,
            input_columns: meta.input_norm.columns.clone(),
            output_columns: meta.target_norm.columns.clone(),
            layers: layers
                .into_iter()
                .map(|l| DenseLayerExport {
                    inputs: l.i,
                    outputs: l.o,
                    weights: l.w.into_iter().map(|v| v as f32).collect(),
                    bias: l.b.into_iter().map(|v| v as f32).collect(),
                    activation: l.act,
                })
                .collect(),
        }
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Checks that the layers fit together and the skip indices are in range.
    pub fn validate(&self) -> Result<()> {
        let shape = |what: String, expected: usize, got: usize| ModelError::Shape { what, expected, got };
        for (k, l) in self.layers.iter().enumerate() {
            if l.weights.len() != l.inputs * l.outputs {
                return Err(shape(format!("layer {k} weights"), l.inputs * l.outputs, l.weights.len()));
            }
            if l.bias.len() != l.outputs {
                return Err(shape(format!("layer {k} bias"), l.outputs, l.bias.len()));
            }
            if k > 0 && l.inputs != self.layers[k - 1].outputs {
                return Err(shape(format!("layer {k} inputs"), self.layers[k - 1].outputs, l.inputs));
            }
        }
        if let Some(l) = &self.linear {
            if (l.inputs, l.outputs) != (self.inputs(), self.outputs()) {
                return Err(shape(
                    "linear map outputs x inputs".into(),
                    self.outputs() * self.inputs(),
                    l.outputs * l.inputs,
                ));
            }
            if l.weights.len() != l.inputs * l.outputs {
                return Err(shape("linear map weights".into(), l.inputs * l.outputs, l.weights.len()));
            }
        }
        Ok(())
    }

    /// The layers alone on one input row, in `f64`.
    pub fn forward_layers(&self, x: &[f32]) -> Vec<f64> {
        let mut h: Vec<f64> = x.iter().map(|&v| v as f64).collect();
        for l in &self.layers {
            h = l.forward(&h);
        }
        h
    }

    /// The full prediction on one input row: the layers plus the linear map.
    pub fn forward(&self, x: &[f32]) -> Vec<f64> {
        let mut y = self.forward_layers(x);
        if let Some(l) = &self.linear {
            let xs: Vec<f64> = x.iter().map(|&v| v as f64).collect();
            for (v, d) in y.iter_mut().zip(l.forward(&xs)) {
                *v += d;
            }
        }
        y
    }
}
