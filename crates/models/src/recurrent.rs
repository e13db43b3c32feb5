//! Fused LSTM and GRU stacks in PyTorch's layout, for the trajectory model.
//!
//! Each layer holds one input weight `weight_ih` (`[4H, in]` for the LSTM, `[3H, in]` for the GRU),
//! one recurrent weight `weight_hh` (`[4H, H]` / `[3H, H]`) and both biases, in PyTorch's names,
//! layout and gate order (LSTM i, f, g, o; GRU r, z, n), with PyTorch's equations:
//!
//! ```text
//! LSTM  i, f, o = sigmoid(W_i* x + b_i* + W_h* h + b_h*)     g = tanh(W_ig x + b_ig + W_hg h + b_hg)
//!       c' = f c + i g                                      h' = o tanh(c')
//! GRU   r, z = sigmoid(W_i* x + b_i* + W_h* h + b_h*)
//!       n = tanh(W_in x + b_in + r (W_hn h + b_hn))          h' = (1 - z) n + z h
//! ```
//!
//! Inputs are batch-first `[batch, time, features]`; the output is the last layer's hidden state
//! at every step, `[batch, time, H]`, and the final states are `[layers, batch, H]` (PyTorch's
//! `h_n`, `c_n`).
//!
//! # How it runs
//! Each layer's input projection `x W_ih^T + b` is one matrix product over all steps (Burn's
//! operations, so autodiff handles it). On Burn's flex backend (plain, or under autodiff without
//! gradient checkpointing) the recurrence over time is then one custom autodiff operation per
//! layer: the forward runs the steps with one matrix product `h W_hh^T` and one fused, vectorised
//! pointwise pass each, keeping the gate activations; the backward is hand-written
//! backpropagation through time (one product per step for the hidden state's gradient, then one
//! product over all steps for `dW_hh`). The gate nonlinearities there are the rational
//! approximations of [`crate::activation`] (within 3e-7 of the exact ones). On other backends
//! (and in [`Lstm::forward_unfused`] / [`Gru::forward_unfused`]) each step is plain Burn
//! operations; the per-step outputs are collected and stacked once (no `slice_assign`).
//!
//! Weights are drawn from a caller's ChaCha8 generator (PyTorch's `U(-1/sqrt(H), 1/sqrt(H))`, in
//! PyTorch's order), never from Burn's global generator, and the parameters are numbered in module
//! order (see [`Lstm::with_param_ids_from`]), so the same seed gives the same bytes.

mod gemm;

use crate::activation::{flex_from, flex_values, sigmoid_approx, tanh_approx, with_simd};
use crate::error::{ModelError, Result};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
use burn::module::{Module, Param, ParamId};
use burn::tensor::{DType, Device, Tensor, TensorData};
use gemm::{Rhs, matmul_tn};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Flex under autodiff, the backend the fused recurrence is written for.
type Ad = Autodiff<Flex, NoCheckpointing>;

/// The size of a recurrent stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecurrentConfig {
    /// Features per step of the input.
    pub input: usize,
    /// Hidden units per layer (`H`).
    pub hidden: usize,
    /// Stacked layers (at least 1).
    pub layers: usize,
}

impl RecurrentConfig {
    /// A config of `layers` layers of `hidden` units on inputs of `input` features.
    pub fn new(input: usize, hidden: usize, layers: usize) -> Self {
        RecurrentConfig { input, hidden, layers }
    }

    fn check(&self) -> Result<()> {
        let bad = |field: &str| ModelError::InvalidConfig {
            field: format!("recurrent.{field}"),
            reason: "must be at least 1".into(),
        };
        if self.input == 0 {
            return Err(bad("input"));
        }
        if self.hidden == 0 {
            return Err(bad("hidden"));
        }
        if self.layers == 0 {
            return Err(bad("layers"));
        }
        Ok(())
    }

    fn init_layers(&self, gates: usize, rng: &mut ChaCha8Rng, device: &Device) -> Result<Vec<RecurrentLayer>> {
        self.check()?;
        let h = self.hidden;
        let k = 1.0 / (h as f32).sqrt();
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-k..k)).collect() };
        let layers = (0..self.layers)
            .map(|l| {
                let inputs = if l == 0 { self.input } else { h };
                // PyTorch's order: weight_ih, weight_hh, bias_ih, bias_hh.
                let w_ih = draw(gates * h * inputs);
                let w_hh = draw(gates * h * h);
                let b_ih = draw(gates * h);
                let b_hh = draw(gates * h);
                RecurrentLayer {
                    weight_ih: param2(w_ih, [gates * h, inputs], device),
                    weight_hh: param2(w_hh, [gates * h, h], device),
                    bias_ih: param1(b_ih, device),
                    bias_hh: param1(b_hh, device),
                }
            })
            .collect();
        Ok(layers)
    }

    /// An LSTM stack with weights drawn from `rng`, parameters numbered from 0.
    pub fn init_lstm(&self, rng: &mut ChaCha8Rng, device: &Device) -> Result<Lstm> {
        Ok(Lstm { layers: self.init_layers(4, rng, device)? }.with_param_ids_from(0))
    }

    /// A GRU stack with weights drawn from `rng`, parameters numbered from 0.
    pub fn init_gru(&self, rng: &mut ChaCha8Rng, device: &Device) -> Result<Gru> {
        Ok(Gru { layers: self.init_layers(3, rng, device)? }.with_param_ids_from(0))
    }
}

fn param2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Param<Tensor<2>> {
    Param::from_data(TensorData::new(values, shape), device)
}

fn param1(values: Vec<f32>, device: &Device) -> Param<Tensor<1>> {
    let n = values.len();
    Param::from_data(TensorData::new(values, [n]), device)
}

/// One recurrent layer's parameters, in PyTorch's names and layout (`G` gates: 4 for the LSTM,
/// 3 for the GRU).
#[derive(Module, Debug)]
pub struct RecurrentLayer {
    /// `[G H, inputs]`: the gates' input weights, stacked in PyTorch's gate order.
    pub weight_ih: Param<Tensor<2>>,
    /// `[G H, H]`: the gates' recurrent weights.
    pub weight_hh: Param<Tensor<2>>,
    /// `[G H]`: the input bias.
    pub bias_ih: Param<Tensor<1>>,
    /// `[G H]`: the recurrent bias.
    pub bias_hh: Param<Tensor<1>>,
}

impl RecurrentLayer {
    fn hidden(&self) -> usize {
        self.weight_hh.dims()[1]
    }

    fn inputs(&self) -> usize {
        self.weight_ih.dims()[1]
    }
}

/// The final states of an [`Lstm`] stack, each `[layers, batch, H]` (PyTorch's `h_n`, `c_n`).
#[derive(Debug, Clone)]
pub struct LstmState {
    /// The hidden states.
    pub h: Tensor<3>,
    /// The cell states.
    pub c: Tensor<3>,
}

/// A stack of LSTM layers (PyTorch's `torch.nn.LSTM(input, H, layers, batch_first=True)`).
#[derive(Module, Debug)]
pub struct Lstm {
    /// The layers, input first.
    pub layers: Vec<RecurrentLayer>,
}

/// A stack of GRU layers (PyTorch's `torch.nn.GRU(input, H, layers, batch_first=True)`).
#[derive(Module, Debug)]
pub struct Gru {
    /// The layers, input first.
    pub layers: Vec<RecurrentLayer>,
}

/// Numbers the parameters `first, first + 1, ...` in module order (each layer's `weight_ih`,
/// `weight_hh`, `bias_ih`, `bias_hh`); returns the next free number.
fn number(layers: &mut [RecurrentLayer], first: u64) -> u64 {
    let mut next = first;
    let mut id = || {
        let i = ParamId::from(next);
        next += 1;
        i
    };
    for l in layers {
        l.weight_ih.id = id();
        l.weight_hh.id = id();
        l.bias_ih.id = id();
        l.bias_hh.id = id();
    }
    next
}

/// `(name, shape, values)` of every parameter under PyTorch's names.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

fn state_dict(layers: &[RecurrentLayer]) -> Vec<NamedTensor> {
    let mut out = Vec::with_capacity(4 * layers.len());
    for (l, layer) in layers.iter().enumerate() {
        let mut push = |name: &str, shape: Vec<usize>, t: TensorData| {
            let v = t.convert::<f32>().try_into_vec::<f32>().expect("f32 weights");
            out.push((format!("{name}_l{l}"), shape, v));
        };
        push("weight_ih", layer.weight_ih.dims().to_vec(), layer.weight_ih.val().into_data());
        push("weight_hh", layer.weight_hh.dims().to_vec(), layer.weight_hh.val().into_data());
        push("bias_ih", layer.bias_ih.dims().to_vec(), layer.bias_ih.val().into_data());
        push("bias_hh", layer.bias_hh.dims().to_vec(), layer.bias_hh.val().into_data());
    }
    out
}

fn from_state_dict(tensors: &[NamedTensor], gates: usize, device: &Device) -> Result<Vec<RecurrentLayer>> {
    let bad = |reason: String| ModelError::InvalidConfig { field: "recurrent state dict".into(), reason };
    let find =
        |name: String| tensors.iter().find(|t| t.0 == name).ok_or_else(|| bad(format!("has no tensor `{name}`")));
    let layers = (0..).take_while(|l| tensors.iter().any(|t| t.0 == format!("weight_ih_l{l}"))).count();
    if layers == 0 {
        return Err(bad("has no `weight_ih_l0`".into()));
    }
    let mut out = Vec::with_capacity(layers);
    for l in 0..layers {
        let (_, s_ih, w_ih) = find(format!("weight_ih_l{l}"))?;
        let (_, s_hh, w_hh) = find(format!("weight_hh_l{l}"))?;
        let (_, s_bi, b_ih) = find(format!("bias_ih_l{l}"))?;
        let (_, s_bh, b_hh) = find(format!("bias_hh_l{l}"))?;
        let gh = s_hh.first().copied().unwrap_or(0);
        let h = gh / gates;
        let ok = s_hh.len() == 2
            && gh == gates * h
            && s_hh[1] == h
            && s_ih.len() == 2
            && s_ih[0] == gh
            && s_bi == &[gh]
            && s_bh == &[gh]
            && w_ih.len() == s_ih.iter().product::<usize>()
            && w_hh.len() == gh * h
            && b_ih.len() == gh
            && b_hh.len() == gh;
        if !ok {
            return Err(bad(format!(
                "layer {l}: shapes {s_ih:?} {s_hh:?} {s_bi:?} {s_bh:?} are not those of {gates} gates"
            )));
        }
        out.push(RecurrentLayer {
            weight_ih: param2(w_ih.clone(), [gh, s_ih[1]], device),
            weight_hh: param2(w_hh.clone(), [gh, h], device),
            bias_ih: param1(b_ih.clone(), device),
            bias_hh: param1(b_hh.clone(), device),
        });
    }
    Ok(out)
}

/// Writes `tensors` as a SafeTensors file (F32, little-endian; header keys sorted, padded to 8
/// bytes), atomically (`<file>.tmp`, then renamed).
pub fn write_safetensors(path: impl AsRef<Path>, tensors: &[NamedTensor]) -> Result<()> {
    let path = path.as_ref();
    let mut sorted: Vec<&NamedTensor> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let mut header = serde_json::Map::new();
    let mut offset = 0usize;
    for (name, shape, values) in &sorted {
        let end = offset + 4 * values.len();
        header
            .insert(name.clone(), serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [offset, end] }));
        offset = end;
    }
    let mut text = serde_json::to_vec(&serde_json::Value::Object(header)).expect("a JSON map serialises");
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let mut bytes = Vec::with_capacity(8 + text.len() + offset);
    bytes.extend_from_slice(&(text.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&text);
    for (_, _, values) in &sorted {
        for v in values.iter() {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let io = |source: std::io::Error| ModelError::Io { path: path.to_path_buf(), source };
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

macro_rules! stack_common {
    ($ty:ident, $gates:expr) => {
        impl $ty {
            /// Renumbers the parameters `first, first + 1, ...` in module order (each layer's
            /// `weight_ih`, `weight_hh`, `bias_ih`, `bias_hh`), so that a model holding this stack
            /// beside other parameters can keep every id distinct and deterministic.
            pub fn with_param_ids_from(mut self, first: u64) -> Self {
                number(&mut self.layers, first);
                self
            }

            /// The number of parameter tensors (4 per layer).
            pub fn param_tensors(&self) -> usize {
                4 * self.layers.len()
            }

            /// Hidden units per layer.
            pub fn hidden(&self) -> usize {
                self.layers[0].hidden()
            }

            /// Input features per step.
            pub fn inputs(&self) -> usize {
                self.layers[0].inputs()
            }

            /// Every parameter as `(name, shape, values)` with PyTorch's names and layouts
            /// (`weight_ih_l0` `[G H, in]`, `weight_hh_l0` `[G H, H]`, `bias_ih_l0`, `bias_hh_l0`,
            /// then `_l1`, ...): what `load_state_dict` of the matching `torch.nn` module takes.
            pub fn state_dict(&self) -> Vec<NamedTensor> {
                state_dict(&self.layers)
            }

            /// A stack from PyTorch-named tensors (as [`Self::state_dict`] gives them), its
            /// parameters numbered from 0.
            pub fn from_state_dict(tensors: &[NamedTensor], device: &Device) -> Result<Self> {
                Ok($ty { layers: from_state_dict(tensors, $gates, device)? }.with_param_ids_from(0))
            }

            /// Writes [`Self::state_dict`] as a SafeTensors file that
            /// `module.load_state_dict(safetensors.torch.load_file(path))` takes as it is.
            pub fn export_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
                write_safetensors(path, &self.state_dict())
            }
        }
    };
}

stack_common!(Lstm, 4);
stack_common!(Gru, 3);

/// The input of each layer as one `[batch * time, features]` matrix and its projection.
fn project(x: Tensor<3>, layer: &RecurrentLayer, fold_hh_bias: bool) -> Tensor<3> {
    let [b, t, f] = x.dims();
    let mut bias = layer.bias_ih.val();
    if fold_hh_bias {
        bias = bias + layer.bias_hh.val();
    }
    let gh = bias.dims()[0];
    let xp = x.reshape([b * t, f]).matmul(layer.weight_ih.val().transpose()) + bias.unsqueeze::<2>();
    xp.reshape([b, t, gh])
}

/// Layer `l` of a `[layers, batch, H]` state.
fn layer_state(s: &Tensor<3>, l: usize) -> Tensor<2> {
    let [_, b, h] = s.dims();
    s.clone().narrow(0, l, 1).reshape([b, h])
}

impl Lstm {
    /// Runs the stack over `x` (`[batch, time, inputs]`) from `state` (zeros if `None`): the
    /// last layer's hidden state at every step (`[batch, time, H]`) and the final states. The
    /// recurrence is fused on flex (see the module notes), plain Burn operations elsewhere.
    pub fn forward(&self, x: Tensor<3>, state: Option<LstmState>) -> (Tensor<3>, LstmState) {
        self.run(x, state, true)
    }

    /// [`Self::forward`] in plain Burn operations on every backend, step by step (the reference
    /// the fused path is tested against).
    pub fn forward_unfused(&self, x: Tensor<3>, state: Option<LstmState>) -> (Tensor<3>, LstmState) {
        self.run(x, state, false)
    }

    fn run(&self, x: Tensor<3>, state: Option<LstmState>, fused: bool) -> (Tensor<3>, LstmState) {
        let [b, t, _] = x.dims();
        let h = self.hidden();
        let device = x.device();
        let (mut hs, mut cs) = (Vec::new(), Vec::new());
        let mut seq = x;
        for (l, layer) in self.layers.iter().enumerate() {
            let (h0, c0) = match &state {
                Some(s) => (layer_state(&s.h, l), layer_state(&s.c, l)),
                None => (Tensor::zeros([b, h], &device), Tensor::zeros([b, h], &device)),
            };
            let xp = project(seq, layer, true);
            let fast = if fused { lstm_fused(xp.clone(), layer.weight_hh.val(), h0.clone(), c0.clone()) } else { None };
            let (out, hn, cn) = match fast {
                Some(ext) => {
                    // `ext` is `[batch, time + 1, H]`: the outputs, then the final cell state.
                    let out = ext.clone().narrow(1, 0, t);
                    let hn = ext.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    let cn = ext.narrow(1, t, 1).reshape([b, h]);
                    (out, hn, cn)
                }
                None => lstm_steps(xp, layer.weight_hh.val(), h0, c0),
            };
            hs.push(hn);
            cs.push(cn);
            seq = out;
        }
        (seq, LstmState { h: Tensor::stack(hs, 0), c: Tensor::stack(cs, 0) })
    }
}

impl Gru {
    /// Runs the stack over `x` (`[batch, time, inputs]`) from `h0` (`[layers, batch, H]`, zeros
    /// if `None`): the last layer's hidden state at every step (`[batch, time, H]`) and the final
    /// hidden states `[layers, batch, H]`. Fused on flex (see the module notes).
    pub fn forward(&self, x: Tensor<3>, h0: Option<Tensor<3>>) -> (Tensor<3>, Tensor<3>) {
        self.run(x, h0, true)
    }

    /// [`Self::forward`] in plain Burn operations on every backend, step by step.
    pub fn forward_unfused(&self, x: Tensor<3>, h0: Option<Tensor<3>>) -> (Tensor<3>, Tensor<3>) {
        self.run(x, h0, false)
    }

    fn run(&self, x: Tensor<3>, state: Option<Tensor<3>>, fused: bool) -> (Tensor<3>, Tensor<3>) {
        let [b, t, _] = x.dims();
        let h = self.hidden();
        let device = x.device();
        let mut hs = Vec::new();
        let mut seq = x;
        for (l, layer) in self.layers.iter().enumerate() {
            let h0 = match &state {
                Some(s) => layer_state(s, l),
                None => Tensor::zeros([b, h], &device),
            };
            let xp = project(seq, layer, false);
            let fast = if fused {
                gru_fused(xp.clone(), layer.weight_hh.val(), layer.bias_hh.val(), h0.clone())
            } else {
                None
            };
            let (out, hn) = match fast {
                Some(out) => {
                    let hn = out.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    (out, hn)
                }
                None => gru_steps(xp, layer.weight_hh.val(), layer.bias_hh.val(), h0),
            };
            hs.push(hn);
            seq = out;
        }
        (seq, Tensor::stack(hs, 0))
    }
}

/// Step `t` of a projected sequence `[batch, time, G H]` as `[batch, G H]`.
fn step(xp: &Tensor<3>, t: usize) -> Tensor<2> {
    let [b, _, g] = xp.dims();
    xp.clone().narrow(1, t, 1).reshape([b, g])
}

/// The LSTM recurrence in Burn's operations (biases already in `xp`).
fn lstm_steps(xp: Tensor<3>, w_hh: Tensor<2>, h0: Tensor<2>, c0: Tensor<2>) -> (Tensor<3>, Tensor<2>, Tensor<2>) {
    let [_, t, _] = xp.dims();
    let w = w_hh.transpose();
    let (mut h, mut c) = (h0, c0);
    let mut outs = Vec::with_capacity(t);
    for s in 0..t {
        let gates = step(&xp, s) + h.matmul(w.clone());
        let mut parts = gates.chunk(4, 1).into_iter();
        let mut next = || parts.next().expect("four gates");
        let (i, f, g, o) = (next(), next(), next(), next());
        let sig = burn::tensor::activation::sigmoid;
        c = sig(f) * c + sig(i) * g.tanh();
        h = sig(o) * c.clone().tanh();
        outs.push(h.clone());
    }
    (Tensor::stack(outs, 1), h, c)
}

/// The GRU recurrence in Burn's operations (`b_ih` already in `xp`).
fn gru_steps(xp: Tensor<3>, w_hh: Tensor<2>, b_hh: Tensor<1>, h0: Tensor<2>) -> (Tensor<3>, Tensor<2>) {
    let [_, t, _] = xp.dims();
    let w = w_hh.transpose();
    let b = b_hh.unsqueeze::<2>();
    let mut h = h0;
    let mut outs = Vec::with_capacity(t);
    for s in 0..t {
        let x = step(&xp, s).chunk(3, 1);
        let hp = (h.clone().matmul(w.clone()) + b.clone()).chunk(3, 1);
        let sig = burn::tensor::activation::sigmoid;
        let r = sig(x[0].clone() + hp[0].clone());
        let z = sig(x[1].clone() + hp[1].clone());
        let n = (x[2].clone() + r * hp[2].clone()).tanh();
        h = n.clone() + z * (h - n);
        outs.push(h.clone());
    }
    (Tensor::stack(outs, 1), h)
}

// ---------------------------------------------------------------------------------------------
// The fused recurrence on flex.

/// Sizes of one layer's recurrence.
#[derive(Debug, Clone, Copy)]
struct Dims {
    batch: usize,
    time: usize,
    hidden: usize,
}

/// The right-hand side `W_hh^T` (`[H, G H]`) of the forward's per-step products.
fn rhs_forward(w_hh: &FlexTensor, g: usize, nh: usize) -> Rhs {
    Rhs::new(&flex_values(w_hh), nh, g, 1, nh, || w_hh.transpose(0, 1))
}

/// The right-hand side `W_hh` (`[G H, H]`) of the backward's per-step products.
fn rhs_backward(w_hh: &FlexTensor, g: usize, nh: usize) -> Rhs {
    Rhs::new(&flex_values(w_hh), g, nh, nh, 1, || w_hh.clone())
}

/// What the LSTM backward needs, time-major.
#[derive(Debug)]
struct LstmSaved {
    dims: Dims,
    /// `[4H, H]`.
    w_hh: FlexTensor,
    /// `[T, B, 4H]`: i, f, g, o after their nonlinearities.
    acts: Vec<f32>,
    /// `[T + 1, B, H]`: `c_{t-1}` at index `t` (`c0` first).
    cells: Vec<f32>,
    /// `[T, B, H]`: `tanh(c_t)`.
    tanh_cells: Vec<f32>,
    /// `[T + 1, B, H]`: `h_{t-1}` at index `t` (`h0` first).
    hiddens: Vec<f32>,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn lstm_cell(x: &[f32], r: &[f32], c_prev: &[f32], act: &mut [f32], c: &mut [f32], tc: &mut [f32], h: &mut [f32]) {
    let n = c.len();
    let (x, r, act) = (&x[..4 * n], &r[..4 * n], &mut act[..4 * n]);
    let (c_prev, tc, h) = (&c_prev[..n], &mut tc[..n], &mut h[..n]);
    for j in 0..n {
        let i = sigmoid_approx(x[j] + r[j]);
        let f = sigmoid_approx(x[n + j] + r[n + j]);
        let g = tanh_approx(x[2 * n + j] + r[2 * n + j]);
        let o = sigmoid_approx(x[3 * n + j] + r[3 * n + j]);
        act[j] = i;
        act[n + j] = f;
        act[2 * n + j] = g;
        act[3 * n + j] = o;
        let cn = f * c_prev[j] + i * g;
        c[j] = cn;
        let t = tanh_approx(cn);
        tc[j] = t;
        h[j] = o * t;
    }
}

/// One step's gradients: `dh` in, `dc` in and out (to `c_{t-1}`), the pre-activation
/// gradients `da` out.
#[inline(always)]
fn lstm_cell_back(act: &[f32], c_prev: &[f32], tc: &[f32], dh: &[f32], dc: &mut [f32], da: &mut [f32]) {
    let n = dc.len();
    let (act, da) = (&act[..4 * n], &mut da[..4 * n]);
    let (c_prev, tc, dh) = (&c_prev[..n], &tc[..n], &dh[..n]);
    for j in 0..n {
        let (i, f, g, o) = (act[j], act[n + j], act[2 * n + j], act[3 * n + j]);
        let t = tc[j];
        let dho = dh[j];
        let dcj = dc[j] + dho * o * (1.0 - t * t);
        da[j] = dcj * g * i * (1.0 - i);
        da[n + j] = dcj * c_prev[j] * f * (1.0 - f);
        da[2 * n + j] = dcj * i * (1.0 - g * g);
        da[3 * n + j] = dho * t * o * (1.0 - o);
        dc[j] = dcj * f;
    }
}

/// The LSTM over time: `xp` `[B, T, 4H]` (biases included), `w_hh` `[4H, H]`. Returns
/// `[B, T + 1, H]` (the hidden states, then the final cell state) and, if `save`, what the
/// backward needs.
fn lstm_forward(
    xp: &[f32],
    w_hh: &FlexTensor,
    h0: &[f32],
    c0: &[f32],
    d: Dims,
    save: bool,
) -> (Vec<f32>, Option<LstmSaved>) {
    let Dims { batch: nb, time: nt, hidden: nh } = d;
    let g = 4 * nh;
    let bh = nb * nh;
    let wt = rhs_forward(w_hh, g, nh);
    let mut hw = vec![0.0f32; nb * g];
    let mut out = vec![0.0f32; nb * (nt + 1) * nh];
    let mut acts = vec![0.0f32; if save { nt * nb * g } else { nb * g }];
    let mut cells = vec![0.0f32; (nt + 1) * bh];
    let mut tanh_cells = vec![0.0f32; if save { nt * bh } else { bh }];
    let mut hiddens = vec![0.0f32; (nt + 1) * bh];
    cells[..bh].copy_from_slice(c0);
    hiddens[..bh].copy_from_slice(h0);
    for t in 0..nt {
        wt.mul_into(&hiddens[t * bh..(t + 1) * bh], nb, nh, &mut hw);
        let (done, rest) = cells.split_at_mut((t + 1) * bh);
        let (c_prev, c_new) = (&done[t * bh..], &mut rest[..bh]);
        let (done, rest) = hiddens.split_at_mut((t + 1) * bh);
        let h_new = &mut rest[..bh];
        let _ = done;
        let act = if save { &mut acts[t * nb * g..(t + 1) * nb * g] } else { &mut acts[..] };
        let tc = if save { &mut tanh_cells[t * bh..(t + 1) * bh] } else { &mut tanh_cells[..] };
        with_simd(|| {
            for b in 0..nb {
                let row = (b * nt + t) * g;
                lstm_cell(
                    &xp[row..row + g],
                    &hw[b * g..(b + 1) * g],
                    &c_prev[b * nh..(b + 1) * nh],
                    &mut act[b * g..(b + 1) * g],
                    &mut c_new[b * nh..(b + 1) * nh],
                    &mut tc[b * nh..(b + 1) * nh],
                    &mut h_new[b * nh..(b + 1) * nh],
                );
            }
        });
        for b in 0..nb {
            let o = (b * (nt + 1) + t) * nh;
            out[o..o + nh].copy_from_slice(&h_new[b * nh..(b + 1) * nh]);
        }
    }
    for b in 0..nb {
        let o = (b * (nt + 1) + nt) * nh;
        out[o..o + nh].copy_from_slice(&cells[nt * bh + b * nh..nt * bh + (b + 1) * nh]);
    }
    let saved = save.then(|| LstmSaved { dims: d, w_hh: w_hh.clone(), acts, cells, tanh_cells, hiddens });
    (out, saved)
}

/// Gradients of the LSTM recurrence from the gradient of its `[B, T + 1, H]` output:
/// `(dxp [B, T, 4H], dw_hh [4H, H], dh0 [B, H], dc0 [B, H])`.
fn lstm_backward(s: &LstmSaved, grad: &[f32]) -> (Vec<f32>, FlexTensor, Vec<f32>, Vec<f32>) {
    let Dims { batch: nb, time: nt, hidden: nh } = s.dims;
    let g = 4 * nh;
    let bh = nb * nh;
    let mut dh = vec![0.0f32; bh];
    let mut dc = vec![0.0f32; bh];
    for b in 0..nb {
        let o = (b * (nt + 1) + nt) * nh;
        dc[b * nh..(b + 1) * nh].copy_from_slice(&grad[o..o + nh]);
    }
    let mut da = vec![0.0f32; nt * nb * g];
    let w = rhs_backward(&s.w_hh, g, nh);
    for t in (0..nt).rev() {
        for b in 0..nb {
            let o = (b * (nt + 1) + t) * nh;
            for (d, &gr) in dh[b * nh..(b + 1) * nh].iter_mut().zip(&grad[o..o + nh]) {
                *d += gr;
            }
        }
        let da_t = &mut da[t * nb * g..(t + 1) * nb * g];
        with_simd(|| {
            for b in 0..nb {
                lstm_cell_back(
                    &s.acts[(t * nb + b) * g..(t * nb + b + 1) * g],
                    &s.cells[t * bh + b * nh..t * bh + (b + 1) * nh],
                    &s.tanh_cells[t * bh + b * nh..t * bh + (b + 1) * nh],
                    &dh[b * nh..(b + 1) * nh],
                    &mut dc[b * nh..(b + 1) * nh],
                    &mut da_t[b * g..(b + 1) * g],
                );
            }
        });
        w.mul_into(da_t, nb, g, &mut dh);
    }
    let dw = flex_from(matmul_tn(&da, nt * nb, g, &s.hiddens[..nt * bh], nh), vec![g, nh]);
    (time_to_batch_major(&da, nt, nb, g), dw, dh, dc)
}

/// `[T, B, F]` to `[B, T, F]`.
fn time_to_batch_major(v: &[f32], nt: usize, nb: usize, f: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; v.len()];
    for t in 0..nt {
        for b in 0..nb {
            out[(b * nt + t) * f..(b * nt + t + 1) * f].copy_from_slice(&v[(t * nb + b) * f..(t * nb + b + 1) * f]);
        }
    }
    out
}

/// What the GRU backward needs, time-major.
#[derive(Debug)]
struct GruSaved {
    dims: Dims,
    /// `[3H, H]`.
    w_hh: FlexTensor,
    /// `[T, B, 3H]`: r, z, n.
    acts: Vec<f32>,
    /// `[T, B, H]`: `W_hn h_{t-1} + b_hn`.
    hn: Vec<f32>,
    /// `[T + 1, B, H]`: `h_{t-1}` at index `t` (`h0` first).
    hiddens: Vec<f32>,
}

#[inline(always)]
fn gru_cell(x: &[f32], hp: &[f32], bias: &[f32], h_prev: &[f32], act: &mut [f32], hn: &mut [f32], h: &mut [f32]) {
    let n = h.len();
    let (x, hp, bias, act) = (&x[..3 * n], &hp[..3 * n], &bias[..3 * n], &mut act[..3 * n]);
    let (h_prev, hn) = (&h_prev[..n], &mut hn[..n]);
    for j in 0..n {
        let r = sigmoid_approx(x[j] + hp[j] + bias[j]);
        let z = sigmoid_approx(x[n + j] + hp[n + j] + bias[n + j]);
        let hnj = hp[2 * n + j] + bias[2 * n + j];
        let nn = tanh_approx(x[2 * n + j] + r * hnj);
        act[j] = r;
        act[n + j] = z;
        act[2 * n + j] = nn;
        hn[j] = hnj;
        h[j] = nn + z * (h_prev[j] - nn);
    }
}

/// One step's gradients: `dh` in (total gradient of `h_t`), out: `dxp` (the input projection's),
/// `dhp` (of `W_hh h + b_hh`) and `dh_direct` (the part of `dh_{t-1}` through `z h`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gru_cell_back(
    act: &[f32],
    hn: &[f32],
    h_prev: &[f32],
    dh: &[f32],
    dxp: &mut [f32],
    dhp: &mut [f32],
    dh_direct: &mut [f32],
) {
    let n = dh.len();
    let (act, dxp, dhp) = (&act[..3 * n], &mut dxp[..3 * n], &mut dhp[..3 * n]);
    let (hn, h_prev, dh_direct) = (&hn[..n], &h_prev[..n], &mut dh_direct[..n]);
    for j in 0..n {
        let (r, z, nn) = (act[j], act[n + j], act[2 * n + j]);
        let d = dh[j];
        let da_n = d * (1.0 - z) * (1.0 - nn * nn);
        let da_z = d * (h_prev[j] - nn) * z * (1.0 - z);
        let da_r = da_n * hn[j] * r * (1.0 - r);
        dxp[j] = da_r;
        dxp[n + j] = da_z;
        dxp[2 * n + j] = da_n;
        dhp[j] = da_r;
        dhp[n + j] = da_z;
        dhp[2 * n + j] = da_n * r;
        dh_direct[j] = d * z;
    }
}

/// The GRU over time: `xp` `[B, T, 3H]` (`b_ih` included), `w_hh` `[3H, H]`, `b_hh` `[3H]`.
fn gru_forward(
    xp: &[f32],
    w_hh: &FlexTensor,
    b_hh: &[f32],
    h0: &[f32],
    d: Dims,
    save: bool,
) -> (Vec<f32>, Option<GruSaved>) {
    let Dims { batch: nb, time: nt, hidden: nh } = d;
    let g = 3 * nh;
    let bh = nb * nh;
    let wt = rhs_forward(w_hh, g, nh);
    let mut hp = vec![0.0f32; nb * g];
    let mut out = vec![0.0f32; nb * nt * nh];
    let mut acts = vec![0.0f32; if save { nt * nb * g } else { nb * g }];
    let mut hn = vec![0.0f32; if save { nt * bh } else { bh }];
    let mut hiddens = vec![0.0f32; (nt + 1) * bh];
    hiddens[..bh].copy_from_slice(h0);
    for t in 0..nt {
        wt.mul_into(&hiddens[t * bh..(t + 1) * bh], nb, nh, &mut hp);
        let (done, rest) = hiddens.split_at_mut((t + 1) * bh);
        let (h_prev, h_new) = (&done[t * bh..], &mut rest[..bh]);
        let act = if save { &mut acts[t * nb * g..(t + 1) * nb * g] } else { &mut acts[..] };
        let hn_t = if save { &mut hn[t * bh..(t + 1) * bh] } else { &mut hn[..] };
        with_simd(|| {
            for b in 0..nb {
                let row = (b * nt + t) * g;
                gru_cell(
                    &xp[row..row + g],
                    &hp[b * g..(b + 1) * g],
                    b_hh,
                    &h_prev[b * nh..(b + 1) * nh],
                    &mut act[b * g..(b + 1) * g],
                    &mut hn_t[b * nh..(b + 1) * nh],
                    &mut h_new[b * nh..(b + 1) * nh],
                );
            }
        });
        for b in 0..nb {
            let o = (b * nt + t) * nh;
            out[o..o + nh].copy_from_slice(&h_new[b * nh..(b + 1) * nh]);
        }
    }
    let saved = save.then(|| GruSaved { dims: d, w_hh: w_hh.clone(), acts, hn, hiddens });
    (out, saved)
}

/// Gradients of the GRU recurrence from the gradient of its `[B, T, H]` output:
/// `(dxp [B, T, 3H], dw_hh [3H, H], db_hh [3H], dh0 [B, H])`.
fn gru_backward(s: &GruSaved, grad: &[f32]) -> (Vec<f32>, FlexTensor, Vec<f32>, Vec<f32>) {
    let Dims { batch: nb, time: nt, hidden: nh } = s.dims;
    let g = 3 * nh;
    let bh = nb * nh;
    let mut dh = vec![0.0f32; bh];
    let mut dh_direct = vec![0.0f32; bh];
    let mut dxp = vec![0.0f32; nt * nb * g];
    let mut dhp = vec![0.0f32; nt * nb * g];
    let w = rhs_backward(&s.w_hh, g, nh);
    let mut back = vec![0.0f32; bh];
    for t in (0..nt).rev() {
        for b in 0..nb {
            let o = (b * nt + t) * nh;
            for (d, &gr) in dh[b * nh..(b + 1) * nh].iter_mut().zip(&grad[o..o + nh]) {
                *d += gr;
            }
        }
        let dxp_t = &mut dxp[t * nb * g..(t + 1) * nb * g];
        let dhp_t = &mut dhp[t * nb * g..(t + 1) * nb * g];
        with_simd(|| {
            for b in 0..nb {
                gru_cell_back(
                    &s.acts[(t * nb + b) * g..(t * nb + b + 1) * g],
                    &s.hn[t * bh + b * nh..t * bh + (b + 1) * nh],
                    &s.hiddens[t * bh + b * nh..t * bh + (b + 1) * nh],
                    &dh[b * nh..(b + 1) * nh],
                    &mut dxp_t[b * g..(b + 1) * g],
                    &mut dhp_t[b * g..(b + 1) * g],
                    &mut dh_direct[b * nh..(b + 1) * nh],
                );
            }
        });
        w.mul_into(dhp_t, nb, g, &mut back);
        for ((d, &direct), &bk) in dh.iter_mut().zip(&dh_direct).zip(&back) {
            *d = direct + bk;
        }
    }
    let mut db = vec![0.0f32; g];
    for row in dhp.chunks_exact(g) {
        for (d, &v) in db.iter_mut().zip(row) {
            *d += v;
        }
    }
    let dw = flex_from(matmul_tn(&dhp, nt * nb, g, &s.hiddens[..nt * bh], nh), vec![g, nh]);
    (time_to_batch_major(&dxp, nt, nb, g), dw, db, dh)
}

/// A tensor's flex primitive, if it lives on plain flex as f32.
fn plain<const D: usize>(t: &Tensor<D>) -> Option<FlexTensor> {
    if t.dtype() != DType::F32 {
        return None;
    }
    t.clone().try_into_primitive::<Flex>().ok()
}

/// A tensor's autodiff-flex primitive, if it lives on flex under autodiff (no checkpointing).
fn tracked<const D: usize>(t: &Tensor<D>) -> Option<FloatTensor<Ad>> {
    if t.dtype() != DType::F32 {
        return None;
    }
    t.clone().try_into_primitive::<Ad>().ok()
}

fn dims_of(xp: &[usize], w_hh: &[usize]) -> Dims {
    Dims { batch: xp[0], time: xp[1], hidden: w_hh[1] }
}

#[derive(Debug)]
struct LstmBackward;

impl Backward<Flex, 4> for LstmBackward {
    type State = Arc<LstmSaved>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state } = ops;
        let grad = grads.consume::<Flex>(&node);
        let Dims { batch: nb, time: nt, hidden: nh } = state.dims;
        let (dxp, dw, dh0, dc0) = lstm_backward(&state, &flex_values(&grad));
        let [p_xp, p_w, p_h0, p_c0] = parents;
        if let Some(p) = p_xp {
            grads.register::<Flex>(p.id, flex_from(dxp, vec![nb, nt, 4 * nh]));
        }
        if let Some(p) = p_w {
            grads.register::<Flex>(p.id, dw);
        }
        if let Some(p) = p_h0 {
            grads.register::<Flex>(p.id, flex_from(dh0, vec![nb, nh]));
        }
        if let Some(p) = p_c0 {
            grads.register::<Flex>(p.id, flex_from(dc0, vec![nb, nh]));
        }
    }
}

/// The fused LSTM recurrence (see the module notes): `[B, T + 1, H]`, or `None` off flex.
fn lstm_fused(xp: Tensor<3>, w_hh: Tensor<2>, h0: Tensor<2>, c0: Tensor<2>) -> Option<Tensor<3>> {
    let [b, t, _] = xp.dims();
    if let (Some(x), Some(w), Some(h), Some(c)) = (plain(&xp), plain(&w_hh), plain(&h0), plain(&c0)) {
        let d = dims_of(&[b, t], &w_hh.dims());
        let (out, _) = lstm_forward(&flex_values(&x), &w, &flex_values(&h), &flex_values(&c), d, false);
        return Some(Tensor::from_primitive::<Flex>(flex_from(out, vec![b, t + 1, d.hidden])));
    }
    let (x, w, h, c) = (tracked(&xp)?, tracked(&w_hh)?, tracked(&h0)?, tracked(&c0)?);
    let d = dims_of(&[b, t], &w_hh.dims());
    drop((xp, w_hh, h0, c0));
    let (x, gx) = x.into_parts();
    let (w, gw) = w.into_parts();
    let (h, gh) = h.into_parts();
    let (c, gc) = c.into_parts();
    let prep = LstmBackward.prepare::<NoCheckpointing>([gx, gw, gh, gc]).compute_bound().stateful();
    let track = matches!(prep, OpsKind::Tracked(_));
    let (out, saved) = lstm_forward(&flex_values(&x), &w, &flex_values(&h), &flex_values(&c), d, track);
    let out = flex_from(out, vec![b, t + 1, d.hidden]);
    let out = match prep {
        OpsKind::Tracked(prep) => prep.finish(Arc::new(saved.expect("saved when tracked")), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[derive(Debug)]
struct GruBackward;

impl Backward<Flex, 4> for GruBackward {
    type State = Arc<GruSaved>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state } = ops;
        let grad = grads.consume::<Flex>(&node);
        let Dims { batch: nb, time: nt, hidden: nh } = state.dims;
        let (dxp, dw, db, dh0) = gru_backward(&state, &flex_values(&grad));
        let [p_xp, p_w, p_b, p_h0] = parents;
        if let Some(p) = p_xp {
            grads.register::<Flex>(p.id, flex_from(dxp, vec![nb, nt, 3 * nh]));
        }
        if let Some(p) = p_w {
            grads.register::<Flex>(p.id, dw);
        }
        if let Some(p) = p_b {
            grads.register::<Flex>(p.id, flex_from(db, vec![3 * nh]));
        }
        if let Some(p) = p_h0 {
            grads.register::<Flex>(p.id, flex_from(dh0, vec![nb, nh]));
        }
    }
}

/// The fused GRU recurrence: `[B, T, H]`, or `None` off flex.
fn gru_fused(xp: Tensor<3>, w_hh: Tensor<2>, b_hh: Tensor<1>, h0: Tensor<2>) -> Option<Tensor<3>> {
    let [b, t, _] = xp.dims();
    if let (Some(x), Some(w), Some(bias), Some(h)) = (plain(&xp), plain(&w_hh), plain(&b_hh), plain(&h0)) {
        let d = dims_of(&[b, t], &w_hh.dims());
        let (out, _) = gru_forward(&flex_values(&x), &w, &flex_values(&bias), &flex_values(&h), d, false);
        return Some(Tensor::from_primitive::<Flex>(flex_from(out, vec![b, t, d.hidden])));
    }
    let (x, w, bias, h) = (tracked(&xp)?, tracked(&w_hh)?, tracked(&b_hh)?, tracked(&h0)?);
    let d = dims_of(&[b, t], &w_hh.dims());
    drop((xp, w_hh, b_hh, h0));
    let (x, gx) = x.into_parts();
    let (w, gw) = w.into_parts();
    let (bias, gb) = bias.into_parts();
    let (h, gh) = h.into_parts();
    let prep = GruBackward.prepare::<NoCheckpointing>([gx, gw, gb, gh]).compute_bound().stateful();
    let track = matches!(prep, OpsKind::Tracked(_));
    let (out, saved) = gru_forward(&flex_values(&x), &w, &flex_values(&bias), &flex_values(&h), d, track);
    let out = flex_from(out, vec![b, t, d.hidden]);
    let out = match prep {
        OpsKind::Tracked(prep) => prep.finish(Arc::new(saved.expect("saved when tracked")), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}
