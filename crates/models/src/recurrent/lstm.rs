//! The LSTM: the stack's forward (fused or step by step), the fused layer's forward and
//! backpropagation through time on flat buffers, and its node in Burn's autodiff graph.

use super::autodiff::{LayerInput, Parents, layer_fused};
use super::batch::{batch_major, chunks, each_chunk, split};
use super::fused::{
    Dims, InputProjection, LayerArgs, LayerGrads, SavedCommon, Wanted, column_sums, saved_input, weight_grads,
};
use super::layer::{Lstm, LstmState, RecurrentLayer, RecurrentPath, layer_state};
use super::reference::{lstm_steps, project};
use crate::activation::{flex_values, sigmoid_approx, tanh_approx, with_simd};
use crate::kernels::gemm::{Kernel, Packed, Rhs, View, gemm};
use crate::kernels::pool::{give, scratch, zeroed};
use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::tensor::Tensor;
use std::sync::Arc;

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
        self.run(LayerInput::Sequence(x), state, path)
    }

    /// [`Self::forward`] of the sequence that is `x` (`[batch, inputs]`) at each of `steps` steps,
    /// without building it: the first layer multiplies its input weights once per sequence, not
    /// once per step. The outputs are those of `forward(x` repeated `steps` times`)` bit for bit;
    /// the gradients of the first layer's input weights (and of `x`) sum over the steps before the
    /// product, so they agree with the repeated sequence's to rounding.
    pub fn forward_repeated(&self, x: Tensor<2>, steps: usize, state: Option<LstmState>) -> (Tensor<3>, LstmState) {
        self.forward_repeated_with(x, steps, state, RecurrentPath::Fused)
    }

    /// [`Self::forward_repeated`] computed the way `path` says (the unfused path repeats `x`).
    pub fn forward_repeated_with(
        &self,
        x: Tensor<2>,
        steps: usize,
        state: Option<LstmState>,
        path: RecurrentPath,
    ) -> (Tensor<3>, LstmState) {
        self.run(LayerInput::Repeated(x, steps), state, path)
    }

    fn run(&self, x: LayerInput, state: Option<LstmState>, path: RecurrentPath) -> (Tensor<3>, LstmState) {
        let [b, t, _] = x.dims();
        let h = self.hidden();
        let device = match &x {
            LayerInput::Sequence(x) => x.device(),
            LayerInput::Repeated(x, _) => x.device(),
        };
        let (mut hs, mut cs) = (Vec::new(), Vec::new());
        let mut input = x;
        for (l, layer) in self.layers.iter().enumerate() {
            let (h0, c0) = match &state {
                Some(s) => (layer_state(&s.h, l), layer_state(&s.c, l)),
                None => (Tensor::zeros([b, h], &device), Tensor::zeros([b, h], &device)),
            };
            let fast = path.kernel().and_then(|k| lstm_layer_fused(&input, layer, &h0, &c0, k));
            let (out, hn, cn) = match fast {
                Some(ext) => {
                    // `ext` is `[batch * time + batch, H]`: the outputs (batch-major), then the
                    // final cell state; both parts contiguous, so the views below copy nothing.
                    let out = ext.clone().narrow(0, 0, b * t).reshape([b, t, h]);
                    let hn = out.clone().narrow(1, t - 1, 1).reshape([b, h]);
                    let cn = ext.narrow(0, b * t, b);
                    (out, hn, cn)
                }
                None => lstm_steps(project(input.into_sequence(), layer, true), layer.weight_hh.val(), h0, c0),
            };
            hs.push(hn);
            cs.push(cn);
            input = LayerInput::Sequence(out);
        }
        let LayerInput::Sequence(seq) = input else { unreachable!("a stack has at least one layer") };
        (seq, LstmState { h: Tensor::stack(hs, 0), c: Tensor::stack(cs, 0) })
    }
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

/// One LSTM layer over time. Returns `[B T + B, H]` (the hidden states, then the final cell
/// state) and, if `save`, what the backward needs.
fn lstm_forward(a: LayerArgs, d: Dims, save: bool) -> (Vec<f32>, Option<LstmSaved>) {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh, .. } = d;
    let (g, bh, rows) = (4 * nh, nb * nh, nt * nb);
    let x_tm = saved_input(a.x, d);
    // Each step's input projection is multiplied inside the recurrence, beside the recurrent
    // product, while its rows are hot (measured faster than one product over all steps first);
    // a repeated input's once per batch range.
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
        let xp = InputProjection::new(&x_tm, &wi, g, d, a.kernel, (b0, nr));
        for t in 0..nt {
            let (hp, hn) = hs.split_at_mut(t + 1);
            let (cp, cn) = cs.split_at_mut(t + 1);
            let (h_prev, h_new, c_prev, c_new) = (&*hp[t], &mut *hn[0], &*cp[t], &mut *cn[0]);
            let (gt, tc) = (&mut *gs[t], &mut *tcs[t]);
            xp.write(t, gt);
            gemm(a.kernel, View::rows(h_prev, nr, nh), Rhs::Packed(&wt), gt, true, false);
            with_simd(
                #[inline(always)]
                || {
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
                },
            );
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

/// The LSTM layer's gradients from the gradient of its `[B T + B, H]` output, each only if
/// `want`ed (both biases get the same gradient).
fn lstm_backward(s: &LstmSaved, grad: &[f32], want: Wanted) -> LayerGrads {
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
            with_simd(
                #[inline(always)]
                || {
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
                },
            );
            gemm(s.common.kernel, View::rows(da_t, nr, g), Rhs::Packed(&w), &mut dh, false, false);
        }
        dh_out[0].copy_from_slice(&dh);
        dc_out[0].copy_from_slice(&dc);
    });
    let shared = weight_grads(&s.common, &da, &da, g, want);
    let db = (want.bias_ih || want.bias_hh).then(|| column_sums(&da, g));
    give(da);
    LayerGrads {
        bias_ih: if want.bias_ih { db.clone() } else { None },
        bias_hh: if want.bias_hh { db } else { None },
        h0: want.h0.then_some(dh0),
        c0: want.c0.then_some(dc0),
        ..shared
    }
}

#[derive(Debug)]
struct LstmBackward;

impl Backward<Flex, 7> for LstmBackward {
    type State = Arc<LstmSaved>;

    fn backward(self, ops: Ops<Self::State, 7>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let parents = Parents::of(&ops);
        let Ops { node, state, .. } = ops;
        let grad = grads.consume::<Flex>(&node);
        let values = lstm_backward(&state, &flex_values(&grad), parents.wanted());
        parents.register(grads, values, state.common.dims, 4);
    }
}

/// The fused LSTM layer (see the module notes) on `kernel`: `[B T + B, H]` (the outputs, then
/// the final cell state), or `None` off flex.
fn lstm_layer_fused(
    x: &LayerInput,
    layer: &RecurrentLayer,
    h0: &Tensor<2>,
    c0: &Tensor<2>,
    kernel: Kernel,
) -> Option<Tensor<2>> {
    layer_fused(LstmBackward, x, layer, &[h0, c0], 1, kernel, lstm_forward)
}
