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
//! On Burn's flex backend (plain, or under autodiff without gradient checkpointing) each layer is
//! one custom autodiff operation on its input and parameters. The forward runs the steps: per
//! step the input projection `x_t W_ih^T` and the recurrent product `h W_hh^T` (both weights
//! packed once per call, accumulated into one buffer while it is hot in cache; measured faster
//! than one product over all steps first) and one fused, vectorised pointwise pass, keeping the
//! gate activations. The batch rows never interact, so the batch is split into one range per
//! rayon thread and each range runs the whole sequence on its own thread. The backward is
//! hand-written backpropagation through time (per step, per batch range, one product for the
//! hidden state's gradient), then one product each over all steps for `dW_hh`, `dW_ih` and the
//! input's gradient. All products go through [`gemm`] (an AVX-512 kernel where the CPU has it,
//! a portable one elsewhere); each output entry is summed in the same order whatever the thread
//! count, so results are the same bit for bit on any number of threads. The gate
//! nonlinearities are the rational approximations of [`crate::activation`] (within 3e-7 of the
//! exact ones). On other backends (and in [`Lstm::forward_unfused`] / [`Gru::forward_unfused`])
//! each step is plain Burn operations; the per-step outputs are collected and stacked once (no
//! `slice_assign`).
//!
//! Weights are drawn from a caller's ChaCha8 generator (PyTorch's `U(-1/sqrt(H), 1/sqrt(H))`, in
//! PyTorch's order), never from Burn's global generator, and the parameters are numbered in module
//! order (see [`Lstm::with_param_ids_from`]), so the same seed gives the same bytes.

pub(crate) mod gemm;
mod pool;

use crate::activation::{flex_from, flex_values, sigmoid_approx, tanh_approx, with_simd};
use crate::error::{ModelError, Result};
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
use burn::module::{Module, Param, ParamId};
use burn::tensor::{DType, Device, Tensor, TensorData};
use gemm::{Kernel, Packed, Rhs, View, gemm};
use pool::{give, scratch, zeroed};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Flex under autodiff, the backend the fused recurrence is written for.
type Ad = Autodiff<Flex, NoCheckpointing>;

/// How [`Lstm::forward_with`] and [`Gru::forward_with`] compute a stack (per call; the backward
/// pass follows the forward's choice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecurrentPath {
    /// The fused recurrence on flex with the fastest matrix kernel this CPU runs (AVX-512 where
    /// present), plain Burn operations on other backends: what `forward` does.
    #[default]
    Fused,
    /// The fused recurrence with the portable matrix kernel even where AVX-512 runs (what a CPU
    /// without it runs; for tests of that path).
    FusedPortable,
    /// Plain Burn operations step by step on every backend (the reference the fused path is
    /// tested against).
    Unfused,
}

impl RecurrentPath {
    /// The matrix kernel of a fused path (`None`: unfused).
    fn kernel(self) -> Option<Kernel> {
        match self {
            RecurrentPath::Fused => Some(Kernel::best()),
            RecurrentPath::FusedPortable => Some(Kernel::Portable),
            RecurrentPath::Unfused => None,
        }
    }
}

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
/// bytes), atomically through [`causarm_layout::atomic`] (a synced temporary file renamed over
/// `path`, then the directory synced).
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
    causarm_layout::atomic::write_atomic(path, &bytes)
        .map_err(|e| ModelError::Io { path: e.path, source: e.source })?;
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
        self.forward_with(x, state, RecurrentPath::Fused)
    }

    /// [`Self::forward`] in plain Burn operations on every backend, step by step (the reference
    /// the fused path is tested against).
    pub fn forward_unfused(&self, x: Tensor<3>, state: Option<LstmState>) -> (Tensor<3>, LstmState) {
        self.forward_with(x, state, RecurrentPath::Unfused)
    }

    /// [`Self::forward`] computed the way `path` says.
    pub fn forward_with(&self, x: Tensor<3>, state: Option<LstmState>, path: RecurrentPath) -> (Tensor<3>, LstmState) {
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
            let fast = path.kernel().and_then(|k| lstm_layer_fused(&seq, layer, &h0, &c0, k));
            let (out, hn, cn) = match fast {
                Some(ext) => {
                    // `ext` is `[batch * time + batch, H]`: the outputs (batch-major), then the
                    // final cell state; both parts contiguous, so the views below copy nothing.
                    let out = ext.clone().narrow(0, 0, b * t).reshape([b, t, h]);
                    let hn = out.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    let cn = ext.narrow(0, b * t, b);
                    (out, hn, cn)
                }
                None => lstm_steps(project(seq, layer, true), layer.weight_hh.val(), h0, c0),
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
        self.forward_with(x, h0, RecurrentPath::Fused)
    }

    /// [`Self::forward`] in plain Burn operations on every backend, step by step.
    pub fn forward_unfused(&self, x: Tensor<3>, h0: Option<Tensor<3>>) -> (Tensor<3>, Tensor<3>) {
        self.forward_with(x, h0, RecurrentPath::Unfused)
    }

    /// [`Self::forward`] computed the way `path` says.
    pub fn forward_with(&self, x: Tensor<3>, state: Option<Tensor<3>>, path: RecurrentPath) -> (Tensor<3>, Tensor<3>) {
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
            let fast = path.kernel().and_then(|k| gru_layer_fused(&seq, layer, &h0, k));
            let (out, hn) = match fast {
                Some(out) => {
                    let out = out.reshape([b, t, h]);
                    let hn = out.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    (out, hn)
                }
                None => gru_steps(project(seq, layer, false), layer.weight_hh.val(), layer.bias_hh.val(), h0),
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
// The fused layers on flex.

/// Sizes of one layer.
#[derive(Debug, Clone, Copy)]
struct Dims {
    batch: usize,
    time: usize,
    inputs: usize,
    hidden: usize,
}

/// Contiguous batch ranges `(first, rows)` of the recurrence, one per rayon thread (at least
/// [`gemm::MR`] rows each): the batch rows never interact, so each range runs the whole sequence
/// on its own thread. Every row's arithmetic is the same whatever the split.
fn chunks(nb: usize) -> Vec<(usize, usize)> {
    let threads = rayon::current_num_threads().max(1);
    let per = nb.div_ceil(threads).div_ceil(gemm::MR).max(1) * gemm::MR;
    (0..nb).step_by(per).map(|b0| (b0, per.min(nb - b0))).collect()
}

/// Splits a time-major `[steps, nb, w]` buffer into, per chunk, its rows at every step.
fn split<'a>(buf: &'a mut [f32], nb: usize, w: usize, chunks: &[(usize, usize)]) -> Vec<Vec<&'a mut [f32]>> {
    let mut out: Vec<Vec<&mut [f32]>> = chunks.iter().map(|_| Vec::new()).collect();
    for step in buf.chunks_mut(nb * w) {
        let mut rest = step;
        for (part, &(_, rows)) in out.iter_mut().zip(chunks) {
            let (head, tail) = rest.split_at_mut(rows * w);
            part.push(head);
            rest = tail;
        }
    }
    out
}

/// Runs `job` on every chunk, in parallel when there are several.
fn each_chunk<T: Send>(parts: Vec<T>, job: impl Fn(T) + Sync + Send) {
    use rayon::prelude::*;
    if parts.len() > 1 { parts.into_par_iter().for_each(job) } else { parts.into_iter().for_each(job) }
}

/// `[B, T, F]` to `[T, B, F]`.
fn batch_to_time_major(v: &[f32], nb: usize, nt: usize, f: usize) -> Vec<f32> {
    let mut out = scratch(nb * nt * f);
    for b in 0..nb {
        for t in 0..nt {
            out[(t * nb + b) * f..(t * nb + b + 1) * f].copy_from_slice(&v[(b * nt + t) * f..(b * nt + t + 1) * f]);
        }
    }
    out
}

/// `[T, B, F]` to `[B, T, F]`.
fn time_to_batch_major(v: &[f32], nt: usize, nb: usize, f: usize) -> Vec<f32> {
    let mut out = scratch(v.len());
    for t in 0..nt {
        for b in 0..nb {
            out[(b * nt + t) * f..(b * nt + t + 1) * f].copy_from_slice(&v[(t * nb + b) * f..(t * nb + b + 1) * f]);
        }
    }
    out
}

/// Column sums of a row-major `[rows, w]` matrix.
fn column_sums(v: &[f32], w: usize) -> Vec<f32> {
    let mut s = zeroed(w);
    for row in v.chunks_exact(w) {
        for (d, &x) in s.iter_mut().zip(row) {
            *d += x;
        }
    }
    s
}

/// A gradient, if asked for.
type Grad = Option<Vec<f32>>;

/// The gradients every layer shares from the pre-activation gradients `dx` (of the input
/// projection, `[T B, G H]`) and `dr` (of the recurrent product, the same as `dx` for the LSTM):
/// `(dx_in [B, T, in], dw_ih [G H, in], dw_hh [G H, H])`, each only if `want`ed.
fn weight_grads(s: &SavedCommon, dx: &[f32], dr: &[f32], g: usize, want: [bool; 3]) -> (Grad, Grad, Grad) {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = s.dims;
    let (rows, k) = (nt * nb, s.kernel);
    let d_in = want[0].then(|| {
        let mut out = scratch(rows * nin);
        gemm(k, View::rows(dx, rows, g), Rhs::View(View::rows(&s.w_ih, g, nin)), &mut out, false, true);
        let d = time_to_batch_major(&out, nt, nb, nin);
        give(out);
        d
    });
    let dw_ih = want[1].then(|| {
        let mut out = scratch(nin * g);
        gemm(k, View::transposed(&s.x_tm, nin, rows), Rhs::View(View::rows(dx, rows, g)), &mut out, false, true);
        let t = gemm::transpose(&out, nin, g);
        give(out);
        t
    });
    let dw_hh = want[2].then(|| {
        let mut out = scratch(nh * g);
        gemm(
            k,
            View::transposed(&s.hiddens[..rows * nh], nh, rows),
            Rhs::View(View::rows(dr, rows, g)),
            &mut out,
            false,
            true,
        );
        let t = gemm::transpose(&out, nh, g);
        give(out);
        t
    });
    (d_in, dw_ih, dw_hh)
}

/// What every layer's backward keeps.
#[derive(Debug)]
struct SavedCommon {
    dims: Dims,
    /// The matrix kernel of the forward (the backward runs the same).
    kernel: Kernel,
    /// `[T B, in]`: the input, time-major.
    x_tm: Vec<f32>,
    /// `[G H, in]`.
    w_ih: Vec<f32>,
    /// `[G H, H]`.
    w_hh: Vec<f32>,
    /// `[T + 1, B, H]`: `h_{t-1}` at index `t` (`h0` first).
    hiddens: Vec<f32>,
}

/// What the LSTM backward needs besides [`SavedCommon`], time-major.
#[derive(Debug)]
struct LstmSaved {
    common: SavedCommon,
    /// `[T, B, 4H]`: i, f, g, o after their nonlinearities.
    acts: Vec<f32>,
    /// `[T + 1, B, H]`: `c_{t-1}` at index `t` (`c0` first).
    cells: Vec<f32>,
    /// `[T, B, H]`: `tanh(c_t)`.
    tanh_cells: Vec<f32>,
}

impl Drop for SavedCommon {
    fn drop(&mut self) {
        give(std::mem::take(&mut self.x_tm));
        give(std::mem::take(&mut self.hiddens));
    }
}

impl Drop for LstmSaved {
    fn drop(&mut self) {
        give(std::mem::take(&mut self.acts));
        give(std::mem::take(&mut self.cells));
        give(std::mem::take(&mut self.tanh_cells));
    }
}

/// One step of one batch row: `a` holds the pre-activations without bias and gets the
/// activations (in place).
#[inline(always)]
fn lstm_cell(a: &mut [f32], bias: &[f32], c_prev: &[f32], c: &mut [f32], tc: &mut [f32], h: &mut [f32]) {
    let n = c.len();
    let (a, bias) = (&mut a[..4 * n], &bias[..4 * n]);
    let (c_prev, tc, h) = (&c_prev[..n], &mut tc[..n], &mut h[..n]);
    for j in 0..n {
        let i = sigmoid_approx(a[j] + bias[j]);
        let f = sigmoid_approx(a[n + j] + bias[n + j]);
        let g = tanh_approx(a[2 * n + j] + bias[2 * n + j]);
        let o = sigmoid_approx(a[3 * n + j] + bias[3 * n + j]);
        a[j] = i;
        a[n + j] = f;
        a[2 * n + j] = g;
        a[3 * n + j] = o;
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

/// Flat values of one layer's operands (`c0` empty for the GRU).
struct LayerArgs<'a> {
    x: &'a [f32],
    w_ih: &'a [f32],
    b_ih: &'a [f32],
    b_hh: &'a [f32],
    w_hh: &'a [f32],
    h0: &'a [f32],
    c0: &'a [f32],
    kernel: Kernel,
}

/// One LSTM layer over time. Returns `[B T + B, H]` (the hidden states, then the final cell
/// state) and, if `save`, what the backward needs.
fn lstm_forward(a: LayerArgs, d: Dims, save: bool) -> (Vec<f32>, Option<LstmSaved>) {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = d;
    let (g, bh, rows) = (4 * nh, nb * nh, nt * nb);
    let x_tm = batch_to_time_major(a.x, nb, nt, nin);
    // Each step's input projection is multiplied inside the recurrence, beside the recurrent
    // product, while its rows are hot (measured faster than one product over all steps first).
    let mut acts = scratch(rows * g);
    let wi = Packed::new(View::transposed(a.w_ih, nin, g));
    let bias: Vec<f32> = a.b_ih.iter().zip(a.b_hh).map(|(x, y)| x + y).collect();
    let wt = Packed::new(View::transposed(a.w_hh, nh, g));
    let mut cells = scratch((nt + 1) * bh);
    let mut hiddens = scratch((nt + 1) * bh);
    let mut tanh_cells = scratch(nt * bh);
    cells[..bh].copy_from_slice(a.c0);
    hiddens[..bh].copy_from_slice(a.h0);
    let ch = chunks(nb);
    let parts: Vec<_> = ch
        .iter()
        .copied()
        .zip(split(&mut acts, nb, g, &ch))
        .zip(split(&mut cells, nb, nh, &ch))
        .zip(split(&mut hiddens, nb, nh, &ch).into_iter().zip(split(&mut tanh_cells, nb, nh, &ch)))
        .collect();
    each_chunk(parts, |((((b0, nr), mut gs), mut cs), (mut hs, mut tcs))| {
        for t in 0..nt {
            let (hp, hn) = hs.split_at_mut(t + 1);
            let (cp, cn) = cs.split_at_mut(t + 1);
            let (h_prev, h_new, c_prev, c_new) = (&*hp[t], &mut *hn[0], &*cp[t], &mut *cn[0]);
            let (gt, tc) = (&mut *gs[t], &mut *tcs[t]);
            gemm(a.kernel, View::rows(&x_tm[(t * nb + b0) * nin..], nr, nin), Rhs::Packed(&wi), gt, false, false);
            gemm(a.kernel, View::rows(h_prev, nr, nh), Rhs::Packed(&wt), gt, true, false);
            with_simd(|| {
                for b in 0..nr {
                    lstm_cell(
                        &mut gt[b * g..(b + 1) * g],
                        &bias,
                        &c_prev[b * nh..(b + 1) * nh],
                        &mut c_new[b * nh..(b + 1) * nh],
                        &mut tc[b * nh..(b + 1) * nh],
                        &mut h_new[b * nh..(b + 1) * nh],
                    );
                }
            });
        }
    });
    let mut out = scratch(nb * (nt + 1) * nh);
    batch_major(&hiddens, nb, nt, nh, &mut out);
    out[nb * nt * nh..].copy_from_slice(&cells[nt * bh..]);
    // Built either way: dropped unsaved, it gives its buffers back.
    let saved = LstmSaved {
        common: SavedCommon { dims: d, kernel: a.kernel, x_tm, w_ih: a.w_ih.to_vec(), w_hh: a.w_hh.to_vec(), hiddens },
        acts,
        cells,
        tanh_cells,
    };
    (out, save.then_some(saved))
}

/// Copies the time-major hidden states `hiddens` (`[T + 1][B][H]`, step 0 the initial state) into
/// the first `B T H` values of `out`, batch-major (`[B][T][H]`, steps 1..=T).
fn batch_major(hiddens: &[f32], nb: usize, nt: usize, nh: usize, out: &mut [f32]) {
    let bh = nb * nh;
    for b in 0..nb {
        for t in 0..nt {
            let o = (b * nt + t) * nh;
            out[o..o + nh].copy_from_slice(&hiddens[(t + 1) * bh + b * nh..(t + 1) * bh + (b + 1) * nh]);
        }
    }
}

/// The LSTM layer's gradients from the gradient of its `[B T + B, H]` output:
/// `[dx, dw_ih, db (both biases), dw_hh, dh0, dc0]`, each only if `want`ed.
fn lstm_backward(s: &LstmSaved, grad: &[f32], want: [bool; 6]) -> [Grad; 6] {
    let Dims { batch: nb, time: nt, hidden: nh, .. } = s.common.dims;
    let (g, bh) = (4 * nh, nb * nh);
    let mut da = scratch(nt * nb * g);
    let mut dh0 = scratch(bh);
    let mut dc0 = scratch(bh);
    let w = Packed::new(View::rows(&s.common.w_hh, g, nh));
    let ch = chunks(nb);
    let parts: Vec<_> = ch
        .iter()
        .copied()
        .zip(split(&mut da, nb, g, &ch))
        .zip(split(&mut dh0, nb, nh, &ch).into_iter().zip(split(&mut dc0, nb, nh, &ch)))
        .collect();
    each_chunk(parts, |(((b0, nr), mut das), (mut dh_out, mut dc_out))| {
        let mut dh = zeroed(nr * nh);
        let mut dc = scratch(nr * nh);
        for b in 0..nr {
            let o = (nb * nt + b0 + b) * nh;
            dc[b * nh..(b + 1) * nh].copy_from_slice(&grad[o..o + nh]);
        }
        for t in (0..nt).rev() {
            for b in 0..nr {
                let o = ((b0 + b) * nt + t) * nh;
                for (d, &gr) in dh[b * nh..(b + 1) * nh].iter_mut().zip(&grad[o..o + nh]) {
                    *d += gr;
                }
            }
            let da_t = &mut *das[t];
            let (acts, cells, tcs) = (&s.acts[t * nb * g..], &s.cells[t * bh..], &s.tanh_cells[t * bh..]);
            with_simd(|| {
                for b in 0..nr {
                    let (r, q) = ((b0 + b) * g, (b0 + b) * nh);
                    lstm_cell_back(
                        &acts[r..r + g],
                        &cells[q..q + nh],
                        &tcs[q..q + nh],
                        &dh[b * nh..(b + 1) * nh],
                        &mut dc[b * nh..(b + 1) * nh],
                        &mut da_t[b * g..(b + 1) * g],
                    );
                }
            });
            gemm(s.common.kernel, View::rows(da_t, nr, g), Rhs::Packed(&w), &mut dh, false, false);
        }
        dh_out[0].copy_from_slice(&dh);
        dc_out[0].copy_from_slice(&dc);
    });
    let (dx, dw_ih, dw_hh) = weight_grads(&s.common, &da, &da, g, [want[0], want[1], want[3]]);
    let db = want[2].then(|| column_sums(&da, g));
    give(da);
    [dx, dw_ih, db, dw_hh, want[4].then_some(dh0), want[5].then_some(dc0)]
}

/// What the GRU backward needs besides [`SavedCommon`], time-major.
#[derive(Debug)]
struct GruSaved {
    common: SavedCommon,
    /// `[T, B, 3H]`: r, z, n.
    acts: Vec<f32>,
    /// `[T, B, H]`: `W_hn h_{t-1} + b_hn`.
    hn: Vec<f32>,
}

impl Drop for GruSaved {
    fn drop(&mut self) {
        give(std::mem::take(&mut self.acts));
        give(std::mem::take(&mut self.hn));
    }
}

/// One step of one batch row: `a` holds the input projection without bias and gets r, z, n.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gru_cell(a: &mut [f32], hp: &[f32], b_ih: &[f32], b_hh: &[f32], h_prev: &[f32], hn: &mut [f32], h: &mut [f32]) {
    let n = h.len();
    let (a, hp, b_ih, b_hh) = (&mut a[..3 * n], &hp[..3 * n], &b_ih[..3 * n], &b_hh[..3 * n]);
    let (h_prev, hn) = (&h_prev[..n], &mut hn[..n]);
    for j in 0..n {
        let r = sigmoid_approx(a[j] + b_ih[j] + hp[j] + b_hh[j]);
        let z = sigmoid_approx(a[n + j] + b_ih[n + j] + hp[n + j] + b_hh[n + j]);
        let hnj = hp[2 * n + j] + b_hh[2 * n + j];
        let nn = tanh_approx(a[2 * n + j] + b_ih[2 * n + j] + r * hnj);
        a[j] = r;
        a[n + j] = z;
        a[2 * n + j] = nn;
        hn[j] = hnj;
        h[j] = nn + z * (h_prev[j] - nn);
    }
}

/// One step's gradients: `dh` in (total gradient of `h_t`) and out (its part through `z h`, to
/// which the caller adds the recurrent product's); `dxp` (of the input projection) and `dhp`
/// (of `W_hh h + b_hh`) out.
#[inline(always)]
fn gru_cell_back(act: &[f32], hn: &[f32], h_prev: &[f32], dh: &mut [f32], dxp: &mut [f32], dhp: &mut [f32]) {
    let n = dh.len();
    let (act, dxp, dhp) = (&act[..3 * n], &mut dxp[..3 * n], &mut dhp[..3 * n]);
    let (hn, h_prev) = (&hn[..n], &h_prev[..n]);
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
        dh[j] = d * z;
    }
}

/// One GRU layer over time: `[B, T, H]` and, if `save`, what the backward needs.
fn gru_forward(a: LayerArgs, d: Dims, save: bool) -> (Vec<f32>, Option<GruSaved>) {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = d;
    let (g, bh, rows) = (3 * nh, nb * nh, nt * nb);
    let x_tm = batch_to_time_major(a.x, nb, nt, nin);
    // Each step's input projection is multiplied inside the recurrence, beside the recurrent
    // product, while its rows are hot (measured faster than one product over all steps first).
    let mut acts = scratch(rows * g);
    let wi = Packed::new(View::transposed(a.w_ih, nin, g));
    let wt = Packed::new(View::transposed(a.w_hh, nh, g));
    let mut hn = scratch(nt * bh);
    let mut hiddens = scratch((nt + 1) * bh);
    hiddens[..bh].copy_from_slice(a.h0);
    let ch = chunks(nb);
    let parts: Vec<_> = ch
        .iter()
        .copied()
        .zip(split(&mut acts, nb, g, &ch))
        .zip(split(&mut hiddens, nb, nh, &ch).into_iter().zip(split(&mut hn, nb, nh, &ch)))
        .collect();
    each_chunk(parts, |(((b0, nr), mut gs), (mut hs, mut hns))| {
        let mut hp = scratch(nr * g);
        for t in 0..nt {
            let (before, after) = hs.split_at_mut(t + 1);
            let (h_prev, h_new) = (&*before[t], &mut *after[0]);
            let (gt, hn_t) = (&mut *gs[t], &mut *hns[t]);
            gemm(a.kernel, View::rows(&x_tm[(t * nb + b0) * nin..], nr, nin), Rhs::Packed(&wi), gt, false, false);
            gemm(a.kernel, View::rows(h_prev, nr, nh), Rhs::Packed(&wt), &mut hp, false, false);
            with_simd(|| {
                for b in 0..nr {
                    gru_cell(
                        &mut gt[b * g..(b + 1) * g],
                        &hp[b * g..(b + 1) * g],
                        a.b_ih,
                        a.b_hh,
                        &h_prev[b * nh..(b + 1) * nh],
                        &mut hn_t[b * nh..(b + 1) * nh],
                        &mut h_new[b * nh..(b + 1) * nh],
                    );
                }
            });
        }
    });
    let mut out = scratch(nb * nt * nh);
    batch_major(&hiddens, nb, nt, nh, &mut out);
    let saved = GruSaved {
        common: SavedCommon { dims: d, kernel: a.kernel, x_tm, w_ih: a.w_ih.to_vec(), w_hh: a.w_hh.to_vec(), hiddens },
        acts,
        hn,
    };
    (out, save.then_some(saved))
}

/// The GRU layer's gradients from the gradient of its `[B, T, H]` output:
/// `[dx, dw_ih, db_ih, db_hh, dw_hh, dh0]`, each only if `want`ed.
fn gru_backward(s: &GruSaved, grad: &[f32], want: [bool; 6]) -> [Grad; 6] {
    let Dims { batch: nb, time: nt, hidden: nh, .. } = s.common.dims;
    let (g, bh) = (3 * nh, nb * nh);
    let mut dxp = scratch(nt * nb * g);
    let mut dhp = scratch(nt * nb * g);
    let mut dh0 = scratch(bh);
    let w = Packed::new(View::rows(&s.common.w_hh, g, nh));
    let ch = chunks(nb);
    let parts: Vec<_> = ch
        .iter()
        .copied()
        .zip(split(&mut dxp, nb, g, &ch))
        .zip(split(&mut dhp, nb, g, &ch).into_iter().zip(split(&mut dh0, nb, nh, &ch)))
        .collect();
    each_chunk(parts, |(((b0, nr), mut dxs), (mut dhs, mut dh_out))| {
        let mut dh = zeroed(nr * nh);
        for t in (0..nt).rev() {
            for b in 0..nr {
                let o = ((b0 + b) * nt + t) * nh;
                for (d, &gr) in dh[b * nh..(b + 1) * nh].iter_mut().zip(&grad[o..o + nh]) {
                    *d += gr;
                }
            }
            let (dx_t, dh_t) = (&mut *dxs[t], &mut *dhs[t]);
            let (acts, hn, hid) = (&s.acts[t * nb * g..], &s.hn[t * bh..], &s.common.hiddens[t * bh..]);
            with_simd(|| {
                for b in 0..nr {
                    let (r, q) = ((b0 + b) * g, (b0 + b) * nh);
                    gru_cell_back(
                        &acts[r..r + g],
                        &hn[q..q + nh],
                        &hid[q..q + nh],
                        &mut dh[b * nh..(b + 1) * nh],
                        &mut dx_t[b * g..(b + 1) * g],
                        &mut dh_t[b * g..(b + 1) * g],
                    );
                }
            });
            gemm(s.common.kernel, View::rows(dh_t, nr, g), Rhs::Packed(&w), &mut dh, true, false);
        }
        dh_out[0].copy_from_slice(&dh);
    });
    let (dx, dw_ih, dw_hh) = weight_grads(&s.common, &dxp, &dhp, g, [want[0], want[1], want[4]]);
    let db_ih = want[2].then(|| column_sums(&dxp, g));
    let db_hh = want[3].then(|| column_sums(&dhp, g));
    give(dxp);
    give(dhp);
    [dx, dw_ih, db_ih, db_hh, dw_hh, want[5].then_some(dh0)]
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

/// One layer's operands as Burn tensors: the input, `weight_ih`, `bias_ih`, `bias_hh`,
/// `weight_hh` and the initial states (one for the GRU, two for the LSTM).
fn operands(
    x: &Tensor<3>,
    layer: &RecurrentLayer,
    states: &[&Tensor<2>],
) -> (Vec<Tensor<3>>, Vec<Tensor<2>>, Vec<Tensor<1>>) {
    let mut two = vec![layer.weight_ih.val(), layer.weight_hh.val()];
    two.extend(states.iter().map(|s| (*s).clone()));
    (vec![x.clone()], two, vec![layer.bias_ih.val(), layer.bias_hh.val()])
}

/// Every operand's flex primitive (plain, or under autodiff), in the order
/// `x, w_ih, b_ih, b_hh, w_hh, states...`; `None` off flex.
fn primitives<P>(
    x: &Tensor<3>,
    layer: &RecurrentLayer,
    states: &[&Tensor<2>],
    get2: impl Fn(&Tensor<2>) -> Option<P>,
    get1: impl Fn(&Tensor<1>) -> Option<P>,
    get3: impl Fn(&Tensor<3>) -> Option<P>,
) -> Option<Vec<P>> {
    let (x3, two, one) = operands(x, layer, states);
    let mut out = vec![get3(&x3[0])?, get2(&two[0])?, get1(&one[0])?, get1(&one[1])?, get2(&two[1])?];
    for s in &two[2..] {
        out.push(get2(s)?);
    }
    Some(out)
}

fn layer_dims(x: &Tensor<3>, layer: &RecurrentLayer) -> Dims {
    let [b, t, f] = x.dims();
    Dims { batch: b, time: t, inputs: f, hidden: layer.hidden() }
}

#[derive(Debug)]
struct LstmBackward;

impl Backward<Flex, 7> for LstmBackward {
    type State = Arc<LstmSaved>;

    fn backward(self, ops: Ops<Self::State, 7>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state } = ops;
        let grad = grads.consume::<Flex>(&node);
        let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = state.common.dims;
        let g = 4 * nh;
        // Parents: x, w_ih, b_ih, b_hh, w_hh, h0, c0; both biases get the same gradient.
        let want = [0, 1, 2, 4, 5, 6].map(|i| parents[i].is_some() || (i == 2 && parents[3].is_some()));
        let [dx, dw_ih, db, dw_hh, dh0, dc0] = lstm_backward(&state, &flex_values(&grad), want);
        let shapes = [vec![nb, nt, nin], vec![g, nin], vec![g], vec![g], vec![g, nh], vec![nb, nh], vec![nb, nh]];
        register(
            grads,
            parents.each_ref().map(|p| p.as_ref().map(|p| p.id)),
            [dx, dw_ih, db.clone(), db, dw_hh, dh0, dc0],
            shapes,
        );
    }
}

/// The fused LSTM layer (see the module notes) on `kernel`: `[B T + B, H]` (the outputs, then
/// the final cell state), or `None` off flex.
fn lstm_layer_fused(
    x: &Tensor<3>,
    layer: &RecurrentLayer,
    h0: &Tensor<2>,
    c0: &Tensor<2>,
    kernel: Kernel,
) -> Option<Tensor<2>> {
    layer_fused(LstmBackward, x, layer, &[h0, c0], 1, kernel, lstm_forward)
}

/// Registers each gradient that was computed with the parent it belongs to.
fn register<const N: usize>(
    grads: &mut Gradients,
    parents: [Option<NodeId>; N],
    values: [Grad; N],
    shapes: [Vec<usize>; N],
) {
    for ((p, v), shape) in parents.into_iter().zip(values).zip(shapes) {
        if let (Some(p), Some(v)) = (p, v) {
            grads.register::<Flex>(p, flex_from(v, shape));
        }
    }
}

/// A layer's forward over flat values: the output and, if asked, what its backward keeps.
type LayerForward<S> = fn(LayerArgs, Dims, bool) -> (Vec<f32>, Option<S>);

/// One fused layer as the custom operation `op` (`N` operands: `x, w_ih, b_ih, b_hh, w_hh`,
/// then the initial states): `forward` over the flat values on `kernel`; its output is
/// `[B T + extra B, H]`.
fn layer_fused<const N: usize, O, S>(
    op: O,
    x: &Tensor<3>,
    layer: &RecurrentLayer,
    states: &[&Tensor<2>],
    extra: usize,
    kernel: Kernel,
    forward: LayerForward<S>,
) -> Option<Tensor<2>>
where
    O: Backward<Flex, N, State = Arc<S>>,
    S: Send + Sync + std::fmt::Debug + 'static,
{
    let d = layer_dims(x, layer);
    let shape = vec![d.batch * (d.time + extra), d.hidden];
    let run = |v: &[FlexTensor], save: bool| {
        let v: Vec<_> = v.iter().map(flex_values).collect();
        let c0: &[f32] = v.get(6).map(|c| &c[..]).unwrap_or(&[]);
        let args = LayerArgs { x: &v[0], w_ih: &v[1], b_ih: &v[2], b_hh: &v[3], w_hh: &v[4], h0: &v[5], c0, kernel };
        forward(args, d, save)
    };
    if let Some(p) = primitives(x, layer, states, plain, plain, plain) {
        let (out, _) = run(&p, false);
        return Some(Tensor::from_primitive::<Flex>(flex_from(out, shape)));
    }
    let p = primitives(x, layer, states, tracked, tracked, tracked)?;
    let (prims, nodes): (Vec<_>, Vec<_>) = p.into_iter().map(|t| t.into_parts()).unzip();
    let nodes: [_; N] = nodes.try_into().ok()?;
    let prep = op.prepare::<NoCheckpointing>(nodes).compute_bound().stateful();
    let track = matches!(prep, OpsKind::Tracked(_));
    let (out, saved) = run(&prims, track);
    drop(prims);
    let out = flex_from(out, shape);
    let out = match prep {
        OpsKind::Tracked(prep) => prep.finish(Arc::new(saved.expect("saved when tracked")), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    };
    Some(Tensor::from_primitive::<Ad>(out))
}

#[derive(Debug)]
struct GruBackward;

impl Backward<Flex, 6> for GruBackward {
    type State = Arc<GruSaved>;

    fn backward(self, ops: Ops<Self::State, 6>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state } = ops;
        let grad = grads.consume::<Flex>(&node);
        let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = state.common.dims;
        let g = 3 * nh;
        let want = [0, 1, 2, 3, 4, 5].map(|i| parents[i].is_some());
        let values = gru_backward(&state, &flex_values(&grad), want);
        let shapes = [vec![nb, nt, nin], vec![g, nin], vec![g], vec![g], vec![g, nh], vec![nb, nh]];
        register(grads, parents.each_ref().map(|p| p.as_ref().map(|p| p.id)), values, shapes);
    }
}

/// The fused GRU layer on `kernel`: `[B T, H]`, or `None` off flex.
fn gru_layer_fused(x: &Tensor<3>, layer: &RecurrentLayer, h0: &Tensor<2>, kernel: Kernel) -> Option<Tensor<2>> {
    layer_fused(GruBackward, x, layer, &[h0], 0, kernel, gru_forward)
}
