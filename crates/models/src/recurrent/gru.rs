//! The GRU: the stack's forward (fused or step by step), the fused layer's forward and
//! backpropagation through time on flat buffers, and its node in Burn's autodiff graph.

use super::autodiff::{LayerInput, Parents, layer_fused};
use super::batch::{batch_major, chunks, each_chunk, split};
use super::fused::{
    Dims, InputProjection, LayerArgs, LayerGrads, SavedCommon, Wanted, column_sums, saved_input, weight_grads,
};
use super::layer::{Gru, RecurrentLayer, RecurrentPath, layer_state};
use super::reference::{gru_steps, project};
use crate::activation::{flex_values, sigmoid_approx, tanh_approx, with_simd};
use crate::kernels::gemm::{Kernel, Packed, Rhs, View, gemm};
use crate::kernels::pool::{give, scratch, zeroed};
use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::tensor::Tensor;
use std::sync::Arc;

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
        self.run(LayerInput::Sequence(x), state, path)
    }

    /// [`Self::forward`] of the sequence that is `x` (`[batch, inputs]`) at each of `steps` steps,
    /// without building it (see [`Lstm::forward_repeated`](super::Lstm::forward_repeated)).
    pub fn forward_repeated(&self, x: Tensor<2>, steps: usize, h0: Option<Tensor<3>>) -> (Tensor<3>, Tensor<3>) {
        self.forward_repeated_with(x, steps, h0, RecurrentPath::Fused)
    }

    /// [`Self::forward_repeated`] computed the way `path` says (the unfused path repeats `x`).
    pub fn forward_repeated_with(
        &self,
        x: Tensor<2>,
        steps: usize,
        h0: Option<Tensor<3>>,
        path: RecurrentPath,
    ) -> (Tensor<3>, Tensor<3>) {
        self.run(LayerInput::Repeated(x, steps), h0, path)
    }

    fn run(&self, x: LayerInput, state: Option<Tensor<3>>, path: RecurrentPath) -> (Tensor<3>, Tensor<3>) {
        let [b, t, _] = x.dims();
        let h = self.hidden();
        let device = match &x {
            LayerInput::Sequence(x) => x.device(),
            LayerInput::Repeated(x, _) => x.device(),
        };
        let mut hs = Vec::new();
        let mut input = x;
        for (l, layer) in self.layers.iter().enumerate() {
            let h0 = match &state {
                Some(s) => layer_state(s, l),
                None => Tensor::zeros([b, h], &device),
            };
            let fast = path.kernel().and_then(|k| gru_layer_fused(&input, layer, &h0, k));
            let (out, hn) = match fast {
                Some(out) => {
                    let out = out.reshape([b, t, h]);
                    let hn = out.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    (out, hn)
                }
                None => gru_steps(
                    project(input.into_sequence(), layer, false),
                    layer.weight_hh.val(),
                    layer.bias_hh.val(),
                    h0,
                ),
            };
            hs.push(hn);
            input = LayerInput::Sequence(out);
        }
        let LayerInput::Sequence(seq) = input else { unreachable!("a stack has at least one layer") };
        (seq, Tensor::stack(hs, 0))
    }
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
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh, .. } = d;
    let (g, bh, rows) = (3 * nh, nb * nh, nt * nb);
    let x_tm = saved_input(a.x, d);
    // Each step's input projection is multiplied inside the recurrence, beside the recurrent
    // product, while its rows are hot (measured faster than one product over all steps first);
    // a repeated input's once per batch range.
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
        let xp = InputProjection::new(&x_tm, &wi, g, d, a.kernel, (b0, nr));
        let mut hp = scratch(nr * g);
        for t in 0..nt {
            let (before, after) = hs.split_at_mut(t + 1);
            let (h_prev, h_new) = (&*before[t], &mut *after[0]);
            let (gt, hn_t) = (&mut *gs[t], &mut *hns[t]);
            xp.write(t, gt);
            gemm(a.kernel, View::rows(h_prev, nr, nh), Rhs::Packed(&wt), &mut hp, false, false);
            with_simd(
                #[inline(always)]
                || {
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
                },
            );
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

/// The GRU layer's gradients from the gradient of its `[B, T, H]` output, each only if `want`ed.
fn gru_backward(s: &GruSaved, grad: &[f32], want: Wanted) -> LayerGrads {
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
            with_simd(
                #[inline(always)]
                || {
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
                },
            );
            gemm(s.common.kernel, View::rows(dh_t, nr, g), Rhs::Packed(&w), &mut dh, true, false);
        }
        dh_out[0].copy_from_slice(&dh);
    });
    let shared = weight_grads(&s.common, &dxp, &dhp, g, want);
    let db_ih = want.bias_ih.then(|| column_sums(&dxp, g));
    let db_hh = want.bias_hh.then(|| column_sums(&dhp, g));
    give(dxp);
    give(dhp);
    LayerGrads { bias_ih: db_ih, bias_hh: db_hh, h0: want.h0.then_some(dh0), ..shared }
}

#[derive(Debug)]
struct GruBackward;

impl Backward<Flex, 6> for GruBackward {
    type State = Arc<GruSaved>;

    fn backward(self, ops: Ops<Self::State, 6>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let parents = Parents::of(&ops);
        let Ops { node, state, .. } = ops;
        let grad = grads.consume::<Flex>(&node);
        let values = gru_backward(&state, &flex_values(&grad), parents.wanted());
        parents.register(grads, values, state.common.dims, 3);
    }
}

/// The fused GRU layer on `kernel`: `[B T, H]`, or `None` off flex.
fn gru_layer_fused(x: &LayerInput, layer: &RecurrentLayer, h0: &Tensor<2>, kernel: Kernel) -> Option<Tensor<2>> {
    layer_fused(GruBackward, x, layer, &[h0], 0, kernel, gru_forward)
}
