//! What the fused LSTM and GRU layers share: their sizes and flat operands, the values every
//! layer's backward keeps, and the gradients by name with the ones every layer computes alike.

use super::batch::{batch_to_time_major, time_to_batch_major};
use crate::kernels::gemm::{self, Kernel, Packed, Rhs, View, gemm};
use crate::kernels::pool::{give, scratch, zeroed};

/// Sizes of one layer.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dims {
    pub(super) batch: usize,
    pub(super) time: usize,
    pub(super) inputs: usize,
    pub(super) hidden: usize,
    /// The input is one `[B, in]` matrix, the same at every step (the trajectory model's
    /// `[s(0), s(T)]`), not a `[B, T, in]` sequence: its projection is computed once.
    pub(super) repeated: bool,
}

impl Dims {
    /// Rows of the saved input: `T B` for a sequence, `B` for a repeated input.
    fn input_rows(&self) -> usize {
        if self.repeated { self.batch } else { self.time * self.batch }
    }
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
    /// `[T B, in]`: the input, time-major (`[B, in]` when [`Dims::repeated`]).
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
/// initial states' are left to the cell). For a repeated input the input projection's gradient
/// is first summed over the steps (`[B, G H]`), then multiplied once.
pub(super) fn weight_grads(s: &SavedCommon, dx: &[f32], dr: &[f32], g: usize, want: Wanted) -> LayerGrads {
    let Dims { batch: nb, time: nt, inputs: nin, hidden: nh, repeated } = s.dims;
    let (rows, k) = (nt * nb, s.kernel);
    let summed = (repeated && (want.input || want.weight_ih)).then(|| step_sums(dx, nb, g));
    let (dx, x_rows) = match &summed {
        Some(sum) => (&sum[..], nb),
        None => (dx, s.dims.input_rows()),
    };
    let d_in = want.input.then(|| {
        let mut out = scratch(x_rows * nin);
        gemm(k, View::rows(dx, x_rows, g), Rhs::View(View::rows(&s.w_ih, g, nin)), &mut out, false, true);
        if repeated {
            return out;
        }
        let d = time_to_batch_major(&out, nt, nb, nin);
        give(out);
        d
    });
    let dw_ih = want.weight_ih.then(|| {
        let mut out = scratch(nin * g);
        gemm(k, View::transposed(&s.x_tm, nin, x_rows), Rhs::View(View::rows(dx, x_rows, g)), &mut out, false, true);
        let t = gemm::transpose(&out, nin, g);
        give(out);
        t
    });
    if let Some(sum) = summed {
        give(sum);
    }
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

/// The sum over steps of a time-major `[T, B, w]` buffer: `[B, w]`, each entry summed in step
/// order.
fn step_sums(v: &[f32], nb: usize, w: usize) -> Vec<f32> {
    let mut s = zeroed(nb * w);
    for step in v.chunks_exact(nb * w) {
        for (d, &x) in s.iter_mut().zip(step) {
            *d += x;
        }
    }
    s
}

/// The layer's input as the forward keeps it: time-major `[T B, in]`, or the `[B, in]` input of
/// a repeated layer as it is.
pub(super) fn saved_input(x: &[f32], d: Dims) -> Vec<f32> {
    if d.repeated {
        let mut v = scratch(x.len());
        v.copy_from_slice(x);
        v
    } else {
        batch_to_time_major(x, d.batch, d.time, d.inputs)
    }
}

/// One batch range's input projection `x_t W_ih^T` at each step: multiplied at every step for a
/// sequence, once for a repeated input (the same bits: the same rows through the same kernel).
pub(super) struct InputProjection<'a> {
    x_tm: &'a [f32],
    wi: &'a Packed,
    dims: Dims,
    kernel: Kernel,
    first: usize,
    rows: usize,
    once: Option<Vec<f32>>,
}

impl<'a> InputProjection<'a> {
    /// The projection of rows `first..first + rows` of the saved input `x_tm` (see
    /// [`saved_input`]) by the packed `W_ih^T` `wi` (`g` columns).
    pub(super) fn new(
        x_tm: &'a [f32],
        wi: &'a Packed,
        g: usize,
        dims: Dims,
        kernel: Kernel,
        (first, rows): (usize, usize),
    ) -> Self {
        let once = dims.repeated.then(|| {
            let mut v = scratch(rows * g);
            gemm(
                kernel,
                View::rows(&x_tm[first * dims.inputs..], rows, dims.inputs),
                Rhs::Packed(wi),
                &mut v,
                false,
                false,
            );
            v
        });
        InputProjection { x_tm, wi, dims, kernel, first, rows, once }
    }

    /// Writes step `t`'s projection into `out` (`[rows, g]`, overwritten).
    pub(super) fn write(&self, t: usize, out: &mut [f32]) {
        match &self.once {
            Some(p) => out[..p.len()].copy_from_slice(p),
            None => {
                let (nb, nin) = (self.dims.batch, self.dims.inputs);
                let x = View::rows(&self.x_tm[(t * nb + self.first) * nin..], self.rows, nin);
                gemm(self.kernel, x, Rhs::Packed(self.wi), out, false, false);
            }
        }
    }
}

impl Drop for InputProjection<'_> {
    fn drop(&mut self) {
        if let Some(p) = self.once.take() {
            give(p);
        }
    }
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
