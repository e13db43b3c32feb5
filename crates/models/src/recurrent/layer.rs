//! The stacks' types and sizes: [`RecurrentConfig`] (and the weights' initialisation from a
//! seeded generator), [`RecurrentPath`], one layer's parameters, [`Lstm`], [`Gru`] and their
//! parameters' numbering.

use crate::error::{ModelError, Result};
use crate::kernels::gemm::Kernel;
use burn::module::{Module, Param, ParamId};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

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
    pub(super) fn kernel(self) -> Option<Kernel> {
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

pub(super) fn param2(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Param<Tensor<2>> {
    Param::from_data(TensorData::new(values, shape), device)
}

pub(super) fn param1(values: Vec<f32>, device: &Device) -> Param<Tensor<1>> {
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
    pub(super) fn hidden(&self) -> usize {
        self.weight_hh.dims()[1]
    }

    pub(super) fn inputs(&self) -> usize {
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

/// Layer `l` of a `[layers, batch, H]` state.
pub(super) fn layer_state(s: &Tensor<3>, l: usize) -> Tensor<2> {
    let [_, b, h] = s.dims();
    s.clone().narrow(0, l, 1).reshape([b, h])
}

// The sizes and parameter numbering both stacks have.
macro_rules! stack_layers {
    ($ty:ident) => {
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
        }
    };
}

stack_layers!(Lstm);
stack_layers!(Gru);
