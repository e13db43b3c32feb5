//! The trajectory model's network (Fig. 4.5, as the thesis's code built it): the standardised
//! `[s(0), s(T)]` repeated at every one of `L` steps, a fused LSTM or GRU stack, then the dense
//! [`Net`] of the forward models applied at every step: its trunk is the time-distributed
//! `Dense(d_r, tanh)`, its heads `Dense(20, tanh) -> linear`, one per state group.

use crate::config::{Activation, RecurrentCell, TmConfig};
use crate::error::Result;
use crate::net::{Net, NetShape};
use crate::recurrent::{Gru, Lstm, RecurrentConfig};
use crate::trainer::{Batcher, Objective, Samples, mean_head_mse};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The recurrent stack and the time-distributed dense network. Exactly one of `lstm` / `gru` is
/// present.
#[derive(Module, Debug)]
pub(crate) struct TmNet {
    pub(crate) lstm: Option<Lstm>,
    pub(crate) gru: Option<Gru>,
    pub(crate) dense: Net,
    #[module(skip)]
    pub(crate) steps: usize,
}

/// The network's shape (the checkpoint header's `network` of kind `recurrent`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct TmShape {
    pub(crate) cell: RecurrentCell,
    pub(crate) layers: usize,
    pub(crate) units: usize,
    pub(crate) head: Vec<usize>,
    pub(crate) steps: usize,
}

impl TmShape {
    pub(crate) fn new(config: &TmConfig) -> Self {
        TmShape {
            cell: config.cell,
            layers: config.layers,
            units: config.units,
            head: config.head.clone(),
            steps: config.steps,
        }
    }

    fn dense(&self, heads: &[usize]) -> NetShape {
        NetShape {
            inputs: self.units,
            trunk: vec![self.units],
            head_hidden: self.head.clone(),
            head_outputs: heads.to_vec(),
            activation: Activation::Tanh,
            linear_skip: false,
        }
    }

    /// A network of this shape on `inputs` features, heads of sizes `heads`, weights drawn from
    /// `rng`: the recurrent stack first (PyTorch's `U(-1/sqrt(H), 1/sqrt(H))`), then the dense part
    /// (Glorot-uniform, zero biases). Parameters are numbered in module order: the dense part's
    /// from 0, the recurrent stack's after them.
    pub(crate) fn init(&self, inputs: usize, heads: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Result<TmNet> {
        let rc = RecurrentConfig::new(inputs, self.units, self.layers);
        let (lstm, gru) = match self.cell {
            RecurrentCell::Lstm => (Some(rc.init_lstm(rng, device)?), None),
            RecurrentCell::Gru => (None, Some(rc.init_gru(rng, device)?)),
        };
        let dense = self.dense(heads).init(rng, device);
        let first = param_tensors(&dense) as u64;
        Ok(TmNet {
            lstm: lstm.map(|l| l.with_param_ids_from(first)),
            gru: gru.map(|g| g.with_param_ids_from(first)),
            dense,
            steps: self.steps,
        })
    }
}

/// The number of parameter tensors of a dense [`Net`] (weights and biases of each layer).
fn param_tensors(net: &Net) -> usize {
    let linear = |l: &burn::nn::Linear| 1 + usize::from(l.bias.is_some());
    net.trunk.iter().map(linear).sum::<usize>()
        + net.heads.iter().map(|h| h.layers.iter().chain(&h.skip).map(linear).sum::<usize>()).sum::<usize>()
}

impl TmNet {
    /// Each head's standardised output `[batch, L, group size]` for standardised inputs
    /// `[batch, 2 state_dim]`.
    pub(crate) fn forward_heads(&self, x: Tensor<2>) -> Vec<Tensor<3>> {
        let [b, _] = x.dims();
        let l = self.steps;
        // The input is the same at every step: the stack multiplies it once per sequence.
        let h = match (&self.lstm, &self.gru) {
            (Some(lstm), _) => lstm.forward_repeated(x, l, None).0,
            (None, Some(gru)) => gru.forward_repeated(x, l, None).0,
            (None, None) => unreachable!("a trajectory network has a recurrent stack"),
        };
        let units = h.dims()[2];
        self.dense
            .forward_heads(h.reshape([b * l, units]))
            .into_iter()
            .map(|y| {
                let g = y.dims()[1];
                y.reshape([b, l, g])
            })
            .collect()
    }

    /// All heads side by side, `[batch, L, state_dim]` (standardised).
    pub(crate) fn forward(&self, x: Tensor<2>) -> Tensor<3> {
        let mut outs = self.forward_heads(x);
        if outs.len() == 1 { outs.pop().expect("one head") } else { Tensor::cat(outs, 2) }
    }

    /// Every parameter value, in module order (for determinism checks).
    pub(crate) fn flat_weights(&self) -> Vec<f32> {
        let mut v = crate::net::flat_weights(&self.dense);
        let dicts = self.lstm.iter().map(Lstm::state_dict).chain(self.gru.iter().map(Gru::state_dict));
        for dict in dicts {
            for (_, _, values) in dict {
                v.extend(values);
            }
        }
        v
    }
}

/// The training samples: standardised inputs `[2 state_dim]`, each head's standardised targets
/// `[L, group size]`, and the raw starts and goals (which L_TM^(II) needs in physical units).
#[derive(Debug, Clone)]
pub(crate) struct TmSamples {
    pub(crate) inputs: Samples,
    pub(crate) targets: Vec<Samples>,
    pub(crate) starts: Samples,
    pub(crate) goals: Samples,
}

/// A batch of [`TmSamples`].
#[derive(Debug, Clone)]
pub(crate) struct TmBatch {
    pub(crate) inputs: Tensor<2>,
    pub(crate) targets: Vec<Tensor<3>>,
    pub(crate) starts: Tensor<2>,
    pub(crate) goals: Tensor<2>,
}

impl Batcher for TmSamples {
    type Batch = TmBatch;

    fn len(&self) -> usize {
        self.inputs.len()
    }

    fn batch(&self, indices: &[usize], device: &Device) -> TmBatch {
        TmBatch {
            inputs: self.inputs.gather(indices, device),
            targets: self.targets.iter().map(|t| t.gather(indices, device)).collect(),
            starts: self.starts.gather(indices, device),
            goals: self.goals.gather(indices, device),
        }
    }
}

impl Objective for TmNet {
    type Batch = TmBatch;

    /// L_TM^(I) (Eq. 4.11): the mean over steps of Eq. 4.2, i.e. the mean over heads of each
    /// head's MSE over batch, steps and columns (every head has the same count at each step).
    fn loss(&self, batch: TmBatch) -> Tensor<1> {
        mean_head_mse(self.forward_heads(batch.inputs), batch.targets)
    }
}
