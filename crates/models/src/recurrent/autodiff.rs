//! A fused layer as one custom operation of Burn's autodiff on flex: its operands' flex
//! primitives (plain or tracked), the operation that runs a cell's forward over their flat values,
//! and its parents, by name, that the cell's gradients are registered with.

use super::fused::{Dims, LayerArgs, LayerGrads, Wanted};
use super::layer::RecurrentLayer;
use crate::activation::{flex_from, flex_values};
use crate::kernels::gemm::Kernel;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor};
use std::sync::Arc;

/// Flex under autodiff, the backend the fused recurrence is written for.
type Ad = Autodiff<Flex, NoCheckpointing>;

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

/// A layer's input: a `[batch, time, features]` sequence, or one `[batch, features]` matrix
/// that is the input at every one of `steps` steps (the first layer of the trajectory model,
/// whose input `[s(0), s(T)]` repeats).
#[derive(Debug, Clone)]
pub(super) enum LayerInput {
    /// A sequence, `[batch, time, features]`.
    Sequence(Tensor<3>),
    /// The same `[batch, features]` at each of the steps.
    Repeated(Tensor<2>, usize),
}

impl LayerInput {
    /// `[batch, time, features]`.
    pub(super) fn dims(&self) -> [usize; 3] {
        match self {
            LayerInput::Sequence(x) => x.dims(),
            LayerInput::Repeated(x, steps) => {
                let [b, f] = x.dims();
                [b, *steps, f]
            }
        }
    }

    /// The input as a sequence (a repeated input repeated, for the unfused path).
    pub(super) fn into_sequence(self) -> Tensor<3> {
        match self {
            LayerInput::Sequence(x) => x,
            LayerInput::Repeated(x, steps) => x.unsqueeze_dim::<3>(1).repeat_dim(1, steps),
        }
    }
}

/// Every operand's flex primitive (plain, or under autodiff), in the order
/// `x, w_ih, b_ih, b_hh, w_hh, states...`; `None` off flex.
fn primitives<P>(
    x: &LayerInput,
    layer: &RecurrentLayer,
    states: &[&Tensor<2>],
    get2: impl Fn(&Tensor<2>) -> Option<P>,
    get1: impl Fn(&Tensor<1>) -> Option<P>,
    get3: impl Fn(&Tensor<3>) -> Option<P>,
) -> Option<Vec<P>> {
    let input = match x {
        LayerInput::Sequence(x) => get3(x)?,
        LayerInput::Repeated(x, _) => get2(x)?,
    };
    let mut out = vec![
        input,
        get2(&layer.weight_ih.val())?,
        get1(&layer.bias_ih.val())?,
        get1(&layer.bias_hh.val())?,
        get2(&layer.weight_hh.val())?,
    ];
    for s in states {
        out.push(get2(s)?);
    }
    Some(out)
}

fn layer_dims(x: &LayerInput, layer: &RecurrentLayer) -> Dims {
    let [b, t, f] = x.dims();
    Dims { batch: b, time: t, inputs: f, hidden: layer.hidden(), repeated: matches!(x, LayerInput::Repeated(..)) }
}

/// The graph nodes of a fused layer's operands, by name (`None` where an operand is not tracked).
#[derive(Debug)]
pub(super) struct Parents {
    input: Option<NodeId>,
    weight_ih: Option<NodeId>,
    bias_ih: Option<NodeId>,
    bias_hh: Option<NodeId>,
    weight_hh: Option<NodeId>,
    h0: Option<NodeId>,
    c0: Option<NodeId>,
}

impl Parents {
    /// The parents of a fused layer's operation, which Burn gives in the order of its operands
    /// (that of [`primitives`]: `x, w_ih, b_ih, b_hh, w_hh, h0`, then `c0` for the LSTM).
    pub(super) fn of<S, const N: usize>(ops: &Ops<S, N>) -> Parents {
        let id = |i: usize| ops.parents.get(i).and_then(|p| p.as_ref().map(|p| p.id));
        Parents {
            input: id(0),
            weight_ih: id(1),
            bias_ih: id(2),
            bias_hh: id(3),
            weight_hh: id(4),
            h0: id(5),
            c0: id(6),
        }
    }

    /// The gradients to compute: those of the tracked operands.
    pub(super) fn wanted(&self) -> Wanted {
        Wanted {
            input: self.input.is_some(),
            weight_ih: self.weight_ih.is_some(),
            weight_hh: self.weight_hh.is_some(),
            bias_ih: self.bias_ih.is_some(),
            bias_hh: self.bias_hh.is_some(),
            h0: self.h0.is_some(),
            c0: self.c0.is_some(),
        }
    }

    /// Registers each gradient that was computed with the parent it belongs to, shaped by the
    /// layer's sizes `d` and its `gates`.
    pub(super) fn register(self, grads: &mut Gradients, values: LayerGrads, d: Dims, gates: usize) {
        let Dims { batch: nb, time: nt, inputs: nin, hidden: nh, repeated } = d;
        let g = gates * nh;
        let input_shape = if repeated { vec![nb, nin] } else { vec![nb, nt, nin] };
        let each = [
            (self.input, values.input, input_shape),
            (self.weight_ih, values.weight_ih, vec![g, nin]),
            (self.bias_ih, values.bias_ih, vec![g]),
            (self.bias_hh, values.bias_hh, vec![g]),
            (self.weight_hh, values.weight_hh, vec![g, nh]),
            (self.h0, values.h0, vec![nb, nh]),
            (self.c0, values.c0, vec![nb, nh]),
        ];
        for (p, v, shape) in each {
            if let (Some(p), Some(v)) = (p, v) {
                grads.register::<Flex>(p, flex_from(v, shape));
            }
        }
    }
}

/// A layer's forward over flat values: the output and, if asked, what its backward keeps.
pub(super) type LayerForward<S> = fn(LayerArgs, Dims, bool) -> (Vec<f32>, Option<S>);

/// One fused layer as the custom operation `op` (`N` operands: `x, w_ih, b_ih, b_hh, w_hh`,
/// then the initial states): `forward` over the flat values on `kernel`; its output is
/// `[B T + extra B, H]`.
pub(super) fn layer_fused<const N: usize, O, S>(
    op: O,
    x: &LayerInput,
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
