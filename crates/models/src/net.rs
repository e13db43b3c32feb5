//! The one Burn network every model is made of: a trunk of dense layers and one or more heads,
//! each a stack of dense layers ending in a linear one. A monolithic MLP is a trunk with one head
//! of a single linear layer.
//!
//! Weights are initialised here, from the training seed (Glorot-uniform weights and zero biases,
//! Keras's defaults, which the thesis's models used), never from Burn's global random generator:
//! that keeps the initial weights a function of the seed alone.

use crate::config::Activation;
use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One head: hidden layers, then the linear output layer; optionally a linear bypass from the
/// network's inputs straight to the head's outputs (no bias: the output layer has one).
#[derive(Module, Debug)]
pub(crate) struct Head {
    pub(crate) layers: Vec<Linear>,
    pub(crate) skip: Option<Linear>,
}

/// A trunk shared by all heads, and the heads.
#[derive(Module, Debug)]
pub(crate) struct Net {
    pub(crate) trunk: Vec<Linear>,
    pub(crate) heads: Vec<Head>,
    #[module(skip)]
    pub(crate) activation: Activation,
}

impl Net {
    /// Numbers the parameters 0, 1, 2, ... in module order. Burn draws a random id for each new
    /// parameter, and the ids are saved with the weights; numbered, the same seed gives the same
    /// checkpoint bytes.
    fn with_sequential_ids(mut self) -> Self {
        let mut next = 0u64;
        let mut number = |l: &mut Linear| {
            l.weight.id = ParamId::from(next);
            next += 1;
            if let Some(bias) = &mut l.bias {
                bias.id = ParamId::from(next);
                next += 1;
            }
        };
        self.trunk.iter_mut().for_each(&mut number);
        for head in &mut self.heads {
            head.layers.iter_mut().for_each(&mut number);
            head.skip.iter_mut().for_each(&mut number);
        }
        self
    }
}

/// The shape of a [`Net`]: enough to rebuild it before loading weights.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct NetShape {
    pub(crate) inputs: usize,
    pub(crate) trunk: Vec<usize>,
    pub(crate) head_hidden: Vec<usize>,
    pub(crate) head_outputs: Vec<usize>,
    pub(crate) activation: Activation,
    pub(crate) linear_skip: bool,
}

/// A dense layer's `(inputs, outputs)`.
type LayerSize = (usize, usize);

impl NetShape {
    /// Each layer's size: the trunk's, then each head's.
    fn layer_sizes(&self) -> (Vec<LayerSize>, Vec<Vec<LayerSize>>) {
        let mut trunk = Vec::new();
        let mut width = self.inputs;
        for &w in &self.trunk {
            trunk.push((width, w));
            width = w;
        }
        let heads = self
            .head_outputs
            .iter()
            .map(|&out| {
                let mut layers = Vec::new();
                let mut hw = width;
                for &w in self.head_hidden.iter().chain(std::iter::once(&out)) {
                    layers.push((hw, w));
                    hw = w;
                }
                layers
            })
            .collect();
        (trunk, heads)
    }

    /// A network of this shape with weights drawn from `rng`.
    pub(crate) fn init(&self, rng: &mut ChaCha8Rng, device: &Device) -> Net {
        let (trunk, heads) = self.layer_sizes();
        let mut layer = |(i, o): (usize, usize)| {
            let limit = (6.0 / (i + o) as f64).sqrt() as f32;
            let w: Vec<f32> = (0..i * o).map(|_| rng.random_range(-limit..limit)).collect();
            linear(w, vec![0.0; o], i, o, device)
        };
        let trunk = trunk.into_iter().map(&mut layer).collect();
        // The bypass starts at zero: the network starts as a plain MLP.
        let heads = heads
            .into_iter()
            .zip(&self.head_outputs)
            .map(|(h, &out)| Head { layers: h.into_iter().map(&mut layer).collect(), skip: self.skip(out, device) })
            .collect();
        Net { trunk, heads, activation: self.activation }.with_sequential_ids()
    }

    /// A network of this shape with zero weights (to load a record into).
    pub(crate) fn zeros(&self, device: &Device) -> Net {
        let (trunk, heads) = self.layer_sizes();
        let layer = |(i, o): (usize, usize)| linear(vec![0.0; i * o], vec![0.0; o], i, o, device);
        Net {
            trunk: trunk.into_iter().map(layer).collect(),
            heads: heads
                .into_iter()
                .zip(&self.head_outputs)
                .map(|(h, &out)| Head { layers: h.into_iter().map(layer).collect(), skip: self.skip(out, device) })
                .collect(),
            activation: self.activation,
        }
        .with_sequential_ids()
    }

    fn skip(&self, outputs: usize, device: &Device) -> Option<Linear> {
        self.linear_skip.then(|| Linear {
            weight: Param::from_data(
                TensorData::new(vec![0.0f32; self.inputs * outputs], [self.inputs, outputs]),
                device,
            ),
            bias: None,
        })
    }
}

/// A Burn `Linear` from input-major (`inputs x outputs`, Burn's layout) weights.
fn linear(weights: Vec<f32>, bias: Vec<f32>, inputs: usize, outputs: usize, device: &Device) -> Linear {
    Linear {
        weight: Param::from_data(TensorData::new(weights, [inputs, outputs]), device),
        bias: Some(Param::from_data(TensorData::new(bias, [outputs]), device)),
    }
}

pub(crate) fn activate(act: Activation, x: Tensor<2>) -> Tensor<2> {
    match act {
        Activation::Identity => x,
        Activation::Relu => burn::tensor::activation::relu(x),
        // Burn flex's own tanh runs forward and backward on one core, element by element. This
        // one is a fused, vectorised, multi-threaded operation on a rational approximation within
        // 3e-7 of tanh (2.6x on the reference MLP; `fused_tanh` is Burn's values bit for bit at
        // 1.7x). The figures it gives differ from Burn's tanh within training noise (see the
        // issue-11 note).
        Activation::Tanh => crate::activation::fast_tanh(x),
        Activation::Sigmoid => burn::tensor::activation::sigmoid(x),
    }
}

impl Net {
    /// Each head's (normalised) output, `[batch, head size]`.
    pub(crate) fn forward_heads(&self, x: Tensor<2>) -> Vec<Tensor<2>> {
        let mut h = x.clone();
        for l in &self.trunk {
            h = activate(self.activation, l.forward(h));
        }
        self.heads
            .iter()
            .map(|head| {
                let n = head.layers.len();
                let mut y = h.clone();
                for (k, l) in head.layers.iter().enumerate() {
                    y = l.forward(y);
                    if k + 1 < n {
                        y = activate(self.activation, y);
                    }
                }
                match &head.skip {
                    Some(skip) => y + skip.forward(x.clone()),
                    None => y,
                }
            })
            .collect()
    }

    /// All heads' outputs side by side, `[batch, total outputs]`.
    pub(crate) fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut outs = self.forward_heads(x);
        if outs.len() == 1 { outs.pop().expect("one head") } else { Tensor::cat(outs, 1) }
    }
}

/// A dense layer's parameters read back to the host: input-major weights (`inputs x outputs`).
#[derive(Debug, Clone)]
pub(crate) struct HostLinear {
    pub(crate) inputs: usize,
    pub(crate) outputs: usize,
    pub(crate) weights_in_major: Vec<f32>,
    pub(crate) bias: Vec<f32>,
}

pub(crate) fn host_linear(l: &Linear) -> HostLinear {
    let w = l.weight.val();
    let [inputs, outputs] = w.dims();
    let weights_in_major = w.into_data().try_into_vec::<f32>().expect("f32 weights");
    let bias = match &l.bias {
        Some(b) => b.val().into_data().try_into_vec::<f32>().expect("f32 bias"),
        None => vec![0.0; outputs],
    };
    HostLinear { inputs, outputs, weights_in_major, bias }
}

/// Every parameter value, in module order (for determinism checks).
pub(crate) fn flat_weights(net: &Net) -> Vec<f32> {
    let mut v = Vec::new();
    for l in net.trunk.iter().chain(net.heads.iter().flat_map(|h| h.layers.iter().chain(&h.skip))) {
        let h = host_linear(l);
        v.extend(h.weights_in_major);
        v.extend(h.bias);
    }
    v
}
