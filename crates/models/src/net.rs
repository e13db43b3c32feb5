//! The one Burn network every model is made of: a trunk of dense layers and one or more heads,
//! each a stack of dense layers ending in a linear one. A monolithic MLP is a trunk with one head
//! of a single linear layer.
//!
//! Weights are initialised here, from the training seed (Glorot-uniform weights and zero biases,
//! Keras's defaults, which the thesis's models used), never from Burn's global random generator:
//! that keeps the initial weights a function of the seed alone.

use crate::activation::{flex_from, flex_values};
use crate::config::Activation;
use crate::kernels::gemm::{Kernel, Rhs, View, gemm};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{DType, Device, Tensor, TensorData};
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
        // one is a fused, vectorised operation (split over threads from 256K values) on a
        // rational approximation within
        // 3e-7 of tanh (2.6x on the reference MLP; `fused_tanh` is Burn's values bit for bit at
        // 1.7x). The figures it gives differ from Burn's tanh within training noise (see the
        // issue-11 note).
        Activation::Tanh => crate::activation::fast_tanh(x),
        Activation::Sigmoid => burn::tensor::activation::sigmoid(x),
    }
}

/// Multiply-adds from which a dense layer's products split their rows over the rayon pool. At the
/// reference MLP's 256 x 256 x 256 a split over two threads trained no faster than one thread
/// (measured, issue-11 note): waking the other thread costs about as much as the half it takes
/// over. Products four times that size and more are split (none of this crate's default models
/// has one).
const DENSE_PARALLEL_MACS: usize = 1 << 26;

/// Whether an `m x k` by `k x n` product is split over the pool.
fn split(m: usize, k: usize, n: usize) -> bool {
    m.saturating_mul(k).saturating_mul(n) >= DENSE_PARALLEL_MACS
}

fn dims2(t: &FlexTensor) -> (usize, usize) {
    let s = t.layout().shape();
    (s[0], s[1])
}

/// The backward of [`matmul`]; its state is the forward's operands.
#[derive(Debug)]
struct MatmulBackward;

impl Backward<Flex, 2> for MatmulBackward {
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state: (x, w) } = ops;
        let grad = grads.consume::<Flex>(&node);
        let ((m, k), n) = (dims2(&x), dims2(&w).1);
        let g = flex_values(&grad);
        let kernel = Kernel::best();
        let [px, pw] = parents;
        if let Some(p) = px {
            // dx = g w^T (`m x k`).
            let wv = flex_values(&w);
            let mut dx = vec![0.0f32; m * k];
            gemm(kernel, View::rows(&g, m, n), Rhs::View(View::transposed(&wv, n, k)), &mut dx, false, split(m, n, k));
            grads.register::<Flex>(p.id, flex_from(dx, vec![m, k]));
        }
        if let Some(p) = pw {
            // dw = x^T g (`k x n`).
            let xv = flex_values(&x);
            let mut dw = vec![0.0f32; k * n];
            gemm(kernel, View::transposed(&xv, k, m), Rhs::View(View::rows(&g, m, n)), &mut dw, false, split(k, m, n));
            grads.register::<Flex>(p.id, flex_from(dw, vec![k, n]));
        }
    }
}

/// `x.matmul(w)` of a batch `[m, k]` and a weight `[k, n]`: on flex (plain, or under autodiff
/// without checkpointing) one custom operation on the crate's blocked AVX-512 kernel, forward and
/// backward (flex's own products run an AVX2 kernel: this one trains the reference MLP about
/// 1.3x faster, see the issue-11 note); elsewhere Burn's `matmul`.
fn matmul(x: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
    if x.dtype() != DType::F32 || w.dtype() != DType::F32 {
        return x.matmul(w);
    }
    let run = |x: &FlexTensor, w: &FlexTensor| {
        let ((m, k), n) = (dims2(x), dims2(w).1);
        let mut out = vec![0.0f32; m * n];
        let (xv, wv) = (flex_values(x), flex_values(w));
        let (view, rhs) = (View::rows(&xv, m, k), Rhs::View(View::rows(&wv, k, n)));
        gemm(Kernel::best(), view, rhs, &mut out, false, split(m, k, n));
        flex_from(out, vec![m, n])
    };
    if let (Ok(xp), Ok(wp)) = (x.clone().try_into_primitive::<Flex>(), w.clone().try_into_primitive::<Flex>()) {
        return Tensor::from_primitive::<Flex>(run(&xp, &wp));
    }
    type Ad = Autodiff<Flex, NoCheckpointing>;
    let (Ok(xa), Ok(wa)) = (x.clone().try_into_primitive::<Ad>(), w.clone().try_into_primitive::<Ad>()) else {
        return x.matmul(w);
    };
    let ((xp, xn), (wp, wn)) = (xa.into_parts(), wa.into_parts());
    let out = run(&xp, &wp);
    let out = match MatmulBackward.prepare::<NoCheckpointing>([xn, wn]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish((xp, wp), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    };
    Tensor::from_primitive::<Ad>(out)
}

/// A dense layer `x w + b` through [`matmul`] (a bias fused into the product's operation measured
/// no faster).
fn dense(l: &Linear, x: Tensor<2>) -> Tensor<2> {
    let y = matmul(x, l.weight.val());
    match &l.bias {
        Some(b) => y + b.val().unsqueeze::<2>(),
        None => y,
    }
}

impl Net {
    /// Each head's (normalised) output, `[batch, head size]`.
    pub(crate) fn forward_heads(&self, x: Tensor<2>) -> Vec<Tensor<2>> {
        let mut h = x.clone();
        for l in &self.trunk {
            h = activate(self.activation, dense(l, h));
        }
        self.heads
            .iter()
            .map(|head| {
                let n = head.layers.len();
                let mut y = h.clone();
                for (k, l) in head.layers.iter().enumerate() {
                    y = dense(l, y);
                    if k + 1 < n {
                        y = activate(self.activation, y);
                    }
                }
                match &head.skip {
                    Some(skip) => y + dense(skip, x.clone()),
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
