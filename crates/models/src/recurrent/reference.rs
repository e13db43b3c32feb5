//! The unfused path: a layer's recurrence step by step in plain Burn operations, on every backend
//! (the reference the fused path is tested against, and the path off flex).

use super::layer::RecurrentLayer;
use burn::tensor::Tensor;

/// The input of each layer as one `[batch * time, features]` matrix and its projection.
pub(super) fn project(x: Tensor<3>, layer: &RecurrentLayer, fold_hh_bias: bool) -> Tensor<3> {
    let [b, t, f] = x.dims();
    let mut bias = layer.bias_ih.val();
    if fold_hh_bias {
        bias = bias + layer.bias_hh.val();
    }
    let gh = bias.dims()[0];
    let xp = x.reshape([b * t, f]).matmul(layer.weight_ih.val().transpose()) + bias.unsqueeze::<2>();
    xp.reshape([b, t, gh])
}

/// Step `t` of a projected sequence `[batch, time, G H]` as `[batch, G H]`.
fn step(xp: &Tensor<3>, t: usize) -> Tensor<2> {
    let [b, _, g] = xp.dims();
    xp.clone().narrow(1, t, 1).reshape([b, g])
}

/// The LSTM recurrence in Burn's operations (biases already in `xp`).
pub(super) fn lstm_steps(
    xp: Tensor<3>,
    w_hh: Tensor<2>,
    h0: Tensor<2>,
    c0: Tensor<2>,
) -> (Tensor<3>, Tensor<2>, Tensor<2>) {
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
pub(super) fn gru_steps(xp: Tensor<3>, w_hh: Tensor<2>, b_hh: Tensor<1>, h0: Tensor<2>) -> (Tensor<3>, Tensor<2>) {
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
