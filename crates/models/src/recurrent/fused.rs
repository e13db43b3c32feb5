//! What the fused LSTM and GRU layers share: their sizes and flat operands, the values every
//! layer's backward keeps, and the gradients by name with the ones every layer computes alike.

use super::batch::time_to_batch_major;
use crate::kernels::gemm::{self, Kernel, Rhs, View, gemm};
use crate::kernels::pool::{give, scratch, zeroed};

/// Sizes of one layer.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dims {
    pub(super) batch: usize,
    pub(super) time: usize,
    pub(super) inputs: usize,
    pub(super) hidden: usize,
}

/// Flat values of one layer's operands (`c0` empty for the GRU).
pub(super) struct LayerArgs<'a> {
    pub(super) x: &'a [f32],
    pub(super) w_ih: &'a [f32],
    pub(super) b_ih: &'a [f32],
    pub(super) b_hh: &'a [f32],
    pub(super) w_hh: &'a [f32],
    pub(super) h0: &'a [f32],
    pub(super) c0: &'a [f32],
    pub(super) kernel: Kernel,
}

/// What every layer's backward keeps.
#[derive(Debug)]
pub(super) struct SavedCommon {
    pub(super) dims: Dims,
    /// The matrix kernel of the forward (the backward runs the same).
    pub(super) kernel: Kernel,
    /// `[T B, in]`: the input, time-major.
    pub(super) x_tm: Vec<f32>,
    /// `[G H, in]`.
    pub(super) w_ih: Vec<f32>,
    /// `[G H, H]`.
    pub(super) w_hh: Vec<f32>,
    /// `[T + 1, B, H]`: `h_{t-1}` at index `t` (`h0` first).
    pub(super) hiddens: Vec<f32>,
}

impl Drop for SavedCommon {
    fn drop(&mut self) {
        give(std::mem::take(&mut self.x_tm));
        give(std::mem::take(&mut self.hiddens));
    }
}

/// A gradient, if asked for.
pub(super) type Grad = Option<Vec<f32>>;

/// Which of a layer's gradients to compute: those of its operands that are tracked.
#[derive(Debug, Clone, Copy)]
pub(super) struct Wanted {
    /// The layer's input `x`.
    pub(super) input: bool,
    /// `weight_ih`.
    pub(super) weight_ih: bool,
    /// `weight_hh`.
    pub(super) weight_hh: bool,
    /// `bias_ih`.
    pub(super) bias_ih: bool,
    /// `bias_hh`.
    pub(super) bias_hh: bool,
    /// The initial hidden state.
    pub(super) h0: bool,
    /// The initial cell state (the LSTM only).
    pub(super) c0: bool,
}

/// A layer's gradients by operand, each `None` unless [`Wanted`] (and `c0` always `None` for the
/// GRU): `input` `[B, T, in]`, `weight_ih` `[G H, in]`, `weight_hh` `[G H, H]`, the biases
/// `[G H]`, the initial states `[B, H]`.
#[derive(Debug, Default)]
pub(super) struct LayerGrads {
    /// Of the layer's input `x`.
    pub(super) input: Grad,
    /// Of `weight_ih`.
    pub(super) weight_ih: Grad,
    /// Of `weight_hh`.
    pub(super) weight_hh: Grad,
    /// Of `bias_ih`.
    pub(super) bias_ih: Grad,
    /// Of `bias_hh`.
    pub(super) bias_hh: Grad,
    /// Of the initial hidden state.
    pub(super) h0: Grad,
    /// Of the initial cell state (the LSTM only).
    pub(super) c0: Grad,
}

/// The gradients every layer shares from the pre-activation gradients `dx` (of the input
/// projection, `[T B, G H]`) and `dr` (of the recurrent product, the same as `dx` for the LSTM):
/// those of the input, `weight_ih` and `weight_hh`, each only if `want`ed (the biases' and the
/// initial states' are left to the cell).
pub(super) fn weight_grads(s: &SavedCommon, dx: &[f32], dr: &[f32], g: usize, want: Wanted) -> LayerGrads {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh } = s.dims;
    let (rows, k) = (nt * nb, s.kernel);
    let d_in = want.input.then(|| {
        let mut out = scratch(rows * nin);
        gemm(k, View::rows(dx, rows, g), Rhs::View(View::rows(&s.w_ih, g, nin)), &mut out, false, true);
        let d = time_to_batch_major(&out, nt, nb, nin);
        give(out);
        d
    });
    let dw_ih = want.weight_ih.then(|| {
        let mut out = scratch(nin * g);
        gemm(k, View::transposed(&s.x_tm, nin, rows), Rhs::View(View::rows(dx, rows, g)), &mut out, false, true);
        let t = gemm::transpose(&out, nin, g);
        give(out);
        t
    });
    let dw_hh = want.weight_hh.then(|| {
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
    LayerGrads { input: d_in, weight_ih: dw_ih, weight_hh: dw_hh, ..LayerGrads::default() }
}

/// Column sums of a row-major `[rows, w]` matrix.
pub(super) fn column_sums(v: &[f32], w: usize) -> Vec<f32> {
    let mut s = zeroed(w);
    for row in v.chunks_exact(w) {
        for (d, &x) in s.iter_mut().zip(row) {
            *d += x;
        }
    }
    s
}
