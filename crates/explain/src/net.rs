//! The evaluation engine behind [`crate::DenseChain`] and [`crate::DenseChainF32`]: one generic
//! forward pass for `f32` and `f64`, and the coalition evaluation that KernelSHAP and exact
//! Shapley values spend their time in.

use crate::matrix::Matrix;
use crate::model::{Activation, DenseLayer};
use crate::simd;
use faer::linalg::matmul::matmul;
use faer::traits::ComplexField;
use faer::{Accum, MatMut, MatRef, Par};
use std::ops::Range;

/// `f32` or `f64`: what the engine computes in.
pub(crate) trait Real:
    ComplexField + Copy + Default + PartialEq + Send + Sync + std::fmt::Debug + 'static + std::ops::Sub<Output = Self>
{
    const ONE: Self;
    fn of(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn activate(act: Activation, xs: &mut [Self]);
    fn first_layer(job: FirstLayer<'_, Self>);
    /// `self * a + b` with one rounding: one FMA instruction in the vectorised kernels.
    fn mul_add_real(self, a: Self, b: Self) -> Self;
}

impl Real for f64 {
    const ONE: Self = 1.0;
    fn of(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn activate(act: Activation, xs: &mut [Self]) {
        simd::apply_in_place(act, xs)
    }
    fn first_layer(job: FirstLayer<'_, Self>) {
        first_layer_f64(job)
    }
    fn mul_add_real(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
}

impl Real for f32 {
    const ONE: Self = 1.0;
    fn of(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn activate(act: Activation, xs: &mut [Self]) {
        simd::apply_in_place_f32(act, xs)
    }
    fn first_layer(job: FirstLayer<'_, Self>) {
        first_layer_f32(job)
    }
    fn mul_add_real(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
}

/// A contiguous diagonal block of a layer: these outputs read only these inputs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Block {
    pub(crate) outputs: Range<usize>,
    pub(crate) inputs: Range<usize>,
}

/// Finds a block-diagonal structure in the nonzero pattern of `layer` worth evaluating block by
/// block: it must save a quarter of the multiply-adds. (With column-major activations even the
/// heads' output blocks of 1 to 7 outputs run several times faster than one dense product.)
fn detect_blocks(layer: &DenseLayer) -> Option<Vec<Block>> {
    let (ni, no) = (layer.inputs(), layer.outputs());
    let w = layer.weights();
    let mut blocks: Vec<Block> = Vec::new();
    for o in 0..no {
        let row = &w[o * ni..(o + 1) * ni];
        let span = row.iter().position(|&v| v != 0.0).map(|f| f..row.iter().rposition(|&v| v != 0.0).unwrap_or(f) + 1);
        let Some(span) = span else {
            // An output with no inputs joins the current block (it is just its bias).
            match blocks.last_mut() {
                Some(cur) => cur.outputs.end = o + 1,
                None => blocks.push(Block { outputs: o..o + 1, inputs: 0..0 }),
            }
            continue;
        };
        let prev_end = blocks.len().checked_sub(2).map_or(0, |p| blocks[p].inputs.end);
        match blocks.last_mut() {
            Some(cur) if cur.inputs.is_empty() || span.start < cur.inputs.end => {
                // Overlaps the current block: merge, unless it reaches back into an earlier one.
                if span.start < prev_end {
                    return None;
                }
                let start = if cur.inputs.is_empty() { span.start } else { cur.inputs.start.min(span.start) };
                cur.inputs = start..cur.inputs.end.max(span.end);
                cur.outputs.end = o + 1;
            }
            _ => blocks.push(Block { outputs: o..o + 1, inputs: span }),
        }
    }
    let area: usize = blocks.iter().map(|b| b.outputs.len() * b.inputs.len()).sum();
    (blocks.len() > 1 && area * 4 <= ni * no * 3).then_some(blocks)
}

#[derive(Debug, Clone, PartialEq)]
struct NetLayer<T> {
    inputs: usize,
    outputs: usize,
    weights: Vec<T>,
    bias: Vec<T>,
    activation: Activation,
    blocks: Option<Vec<Block>>,
}

/// A chain of dense layers in `T`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Net<T> {
    layers: Vec<NetLayer<T>>,
    /// The first layer's weights transposed (`inputs x outputs`): row `i` is what input `i` adds.
    first_t: Vec<T>,
}

/// Rows per forward block: one block's activations stay in the L2 cache.
pub(crate) const FORWARD_BLOCK: usize = 512;

impl<T: Real> Net<T> {
    pub(crate) fn new(layers: &[DenseLayer]) -> Self {
        let layers: Vec<NetLayer<T>> = layers
            .iter()
            .map(|l| NetLayer {
                inputs: l.inputs(),
                outputs: l.outputs(),
                weights: l.weights().iter().map(|&v| T::of(v)).collect(),
                bias: l.bias().iter().map(|&v| T::of(v)).collect(),
                activation: l.activation(),
                blocks: detect_blocks(l),
            })
            .collect();
        let f = &layers[0];
        let mut first_t = vec![T::default(); f.inputs * f.outputs];
        for o in 0..f.outputs {
            for i in 0..f.inputs {
                first_t[i * f.outputs + o] = f.weights[o * f.inputs + i];
            }
        }
        Self { layers, first_t }
    }

    pub(crate) fn n_inputs(&self) -> usize {
        self.layers[0].inputs
    }

    pub(crate) fn n_outputs(&self) -> usize {
        self.layers.last().expect("non-empty").outputs
    }

    fn widest(&self) -> usize {
        self.layers.iter().map(|l| l.outputs.max(l.inputs)).max().expect("non-empty")
    }

    /// Pre-activations of layer `k`: `z = a W^T + b` for the rows of `a` (any layout).
    pub(crate) fn layer_forward(&self, k: usize, a: MatRef<'_, T>, mut z: MatMut<'_, T>) {
        let layer = &self.layers[k];
        if z.col_stride() == 1 {
            for r in 0..z.nrows() {
                let mut row = z.as_mut().row_mut(r);
                let row = row.as_mut().try_as_row_major_mut().expect("unit column stride");
                row.as_slice_mut().copy_from_slice(&layer.bias);
            }
        } else {
            for (o, &b) in layer.bias.iter().enumerate() {
                let mut col = z.as_mut().col_mut(o);
                match col.as_mut().try_as_col_major_mut() {
                    Some(c) => c.as_slice_mut().fill(b),
                    None => col.fill(b),
                }
            }
        }
        let w = MatRef::from_row_major_slice(&layer.weights, layer.outputs, layer.inputs);
        match &layer.blocks {
            None => matmul(z.as_mut(), Accum::Add, a, w.transpose(), T::ONE, Par::Seq),
            Some(blocks) => {
                for b in blocks.iter().filter(|b| !b.inputs.is_empty()) {
                    matmul(
                        z.as_mut().subcols_mut(b.outputs.start, b.outputs.len()),
                        Accum::Add,
                        a.subcols(b.inputs.start, b.inputs.len()),
                        w.submatrix(b.outputs.start, b.inputs.start, b.outputs.len(), b.inputs.len()).transpose(),
                        T::ONE,
                        Par::Seq,
                    );
                }
            }
        }
    }

    /// Runs layers `from..` on `n` rows whose layer-`from` input is in `bufs[from % 2]`; layer `k`
    /// reads buffer `k % 2` and writes the other. Buffers are column-major (`n x width`, one unit's
    /// values contiguous over the rows): then the products need no repacking of the activations,
    /// which made the heads' narrow blocks five times faster than row-major. Returns the index of
    /// the buffer that holds the outputs.
    fn run_from(&self, from: usize, n: usize, bufs: &mut [Vec<T>; 2]) -> usize {
        for k in from..self.layers.len() {
            let layer = &self.layers[k];
            let [b0, b1] = bufs;
            let (src, dst) = if k % 2 == 0 { (&*b0, b1) } else { (&*b1, b0) };
            let a = MatRef::from_column_major_slice(&src[..n * layer.inputs], n, layer.inputs);
            let z = &mut dst[..n * layer.outputs];
            self.layer_forward(k, a, MatMut::from_column_major_slice_mut(z, n, layer.outputs));
            T::activate(layer.activation, z);
        }
        self.layers.len() % 2
    }

    /// Activation of layer 0 in place, then the rest: for rows whose first pre-activations are in
    /// `bufs[1]`. Returns the buffer holding the outputs.
    fn run_after_first(&self, n: usize, bufs: &mut [Vec<T>; 2]) -> usize {
        let first = &self.layers[0];
        T::activate(first.activation, &mut bufs[1][..n * first.outputs]);
        self.run_from(1, n, bufs)
    }

    pub(crate) fn predict_batch(&self, inputs: &[f64], rows: usize, outputs: &mut [f64]) {
        let (d, o) = (self.n_inputs(), self.n_outputs());
        assert_eq!(inputs.len(), rows * d, "predict_batch: input length");
        assert_eq!(outputs.len(), rows * o, "predict_batch: output length");
        let widest = self.widest();
        let mut bufs = [vec![T::default(); FORWARD_BLOCK * widest], vec![T::default(); FORWARD_BLOCK * widest]];
        for start in (0..rows).step_by(FORWARD_BLOCK) {
            let n = FORWARD_BLOCK.min(rows - start);
            // Row-major f64 in, column-major T inside, row-major f64 out.
            for (r, row) in inputs[start * d..(start + n) * d].chunks_exact(d).enumerate() {
                for (i, &v) in row.iter().enumerate() {
                    bufs[0][i * n + r] = T::of(v);
                }
            }
            let out = &bufs[self.run_from(0, n, &mut bufs)];
            for (r, dst) in outputs[start * o..(start + n) * o].chunks_exact_mut(o).enumerate() {
                for (j, v) in dst.iter_mut().enumerate() {
                    *v = out[j * n + r].to_f64();
                }
            }
        }
    }

    /// [`crate::BatchModel::coalition_means`] for a chain. The first layer is affine, so a synthetic
    /// row's pre-activations are the background row's plus what the coalition's features change:
    /// `z(S, b) = z(b) + sum_{i in S} (x_i - b_i) W[:, i]`, or from the other side,
    /// `z(all, b) - sum_{i in F \ S} (x_i - b_i) W[:, i]`. Taking the smaller side makes the first
    /// layer nearly free (shap's coalitions are mostly small or nearly full) and no synthetic rows
    /// are built.
    pub(crate) fn coalition_means(
        &self,
        x: &[f64],
        background: &Matrix,
        features: &[usize],
        masks: &[bool],
        out: &mut [f64],
    ) {
        let (d, o, nb, nf) = (self.n_inputs(), self.n_outputs(), background.rows(), features.len());
        let h = self.layers[0].outputs;
        let n_coal = masks.len().checked_div(nf).unwrap_or(0);
        assert_eq!(masks.len(), n_coal * nf, "coalition_means: mask length");
        assert_eq!(out.len(), n_coal * o, "coalition_means: output length");
        if nf == 0 || nb == 0 {
            return;
        }
        // Column-major background, its pre-activations, and those with every listed feature from x.
        let mut bg = vec![T::default(); nb * d];
        for b in 0..nb {
            for (i, &v) in background.row(b).iter().enumerate() {
                bg[i * nb + b] = T::of(v);
            }
        }
        let mut z_bg = vec![T::default(); nb * h];
        self.layer_forward(
            0,
            MatRef::from_column_major_slice(&bg, nb, d),
            MatMut::from_column_major_slice_mut(&mut z_bg, nb, h),
        );
        let delta: Vec<T> =
            features.iter().flat_map(|&f| (0..nb).map(move |b| T::of(x[f] - background.get(b, f)))).collect();
        let w_f: Vec<T> = features.iter().flat_map(|&f| self.first_t[f * h..(f + 1) * h].iter().copied()).collect();
        let mut z_all = vec![T::default(); nb * h];
        T::first_layer(FirstLayer {
            plus: &z_bg,
            minus: &z_bg,
            delta: &delta,
            w: &w_f,
            lists: &[(true, (0..nf).collect())],
            nb,
            h,
            z: &mut z_all,
        });
        let per_batch = (FORWARD_BLOCK / nb).max(1);
        let rows_max = per_batch * nb;
        let widest = self.widest();
        let mut bufs = [vec![T::default(); rows_max * widest], vec![T::default(); rows_max * widest]];
        let mut lists: Vec<(bool, Vec<usize>)> = Vec::with_capacity(per_batch);
        for c0 in (0..n_coal).step_by(per_batch) {
            let nc = per_batch.min(n_coal - c0);
            lists.clear();
            for c in c0..c0 + nc {
                let m = &masks[c * nf..(c + 1) * nf];
                let taken = m.iter().filter(|&&t| t).count();
                // From the background adding the taken features, or from all-taken removing the others.
                let add = 2 * taken <= nf;
                lists.push((add, (0..nf).filter(|&k| m[k] == add).collect()));
            }
            let n = nc * nb;
            T::first_layer(FirstLayer {
                plus: &z_bg,
                minus: &z_all,
                delta: &delta,
                w: &w_f,
                lists: &lists,
                nb,
                h,
                z: &mut bufs[1][..n * h],
            });
            let res = &bufs[self.run_after_first(n, &mut bufs)];
            for k in 0..nc {
                for j in 0..o {
                    let col = &res[j * n + k * nb..j * n + (k + 1) * nb];
                    out[(c0 + k) * o + j] = col.iter().map(|v| v.to_f64()).sum::<f64>() / nb as f64;
                }
            }
        }
    }
}

/// One call of the first-layer kernel. For coalition `k`, unit `u` and background row `b`:
/// `z[u][k nb + b] = plus[u][b] + sum_{j in list_k} w[j][u] delta[j][b]` when the list adds
/// features, `minus[u][b] - ...` when it removes them. `plus`, `minus` (`nb x h`), `delta`
/// (`nb x features`) and `z` (`lists * nb x h`) are column-major; `w` is `features x h`, row-major.
pub(crate) struct FirstLayer<'a, T> {
    plus: &'a [T],
    minus: &'a [T],
    delta: &'a [T],
    w: &'a [T],
    lists: &'a [(bool, Vec<usize>)],
    nb: usize,
    h: usize,
    z: &'a mut [T],
}

/// Background rows per register-held accumulator (two AVX-512 registers of `f32`).
const LANES: usize = 32;

#[inline(always)]
fn first_layer_body<T: Real + std::ops::Mul<Output = T>>(job: FirstLayer<'_, T>) {
    let FirstLayer { plus, minus, delta, w, lists, nb, h, z } = job;
    let n = lists.len() * nb;
    for (k, (add, list)) in lists.iter().enumerate() {
        let base = if *add { plus } else { minus };
        let sign = if *add { T::ONE } else { T::of(-1.0) };
        for u in 0..h {
            let dst = &mut z[u * n + k * nb..u * n + (k + 1) * nb];
            let src = &base[u * nb..(u + 1) * nb];
            if nb < LANES {
                dst.copy_from_slice(src);
                for &j in list {
                    let a = sign * w[j * h + u];
                    for (zv, &dv) in dst.iter_mut().zip(&delta[j * nb..(j + 1) * nb]) {
                        *zv = a.mul_add_real(dv, *zv);
                    }
                }
                continue;
            }
            // A register-sized run of background rows accumulates over every listed feature; the
            // last run is moved back to end at `nb` (recomputing a few rows identically) instead
            // of being finished lane by lane.
            let mut b0 = 0;
            loop {
                let start = b0.min(nb - LANES);
                let mut acc = [T::default(); LANES];
                acc.copy_from_slice(&src[start..start + LANES]);
                for &j in list {
                    let a = sign * w[j * h + u];
                    let dj = &delta[j * nb + start..j * nb + start + LANES];
                    for l in 0..LANES {
                        acc[l] = a.mul_add_real(dj[l], acc[l]);
                    }
                }
                dst[start..start + LANES].copy_from_slice(&acc);
                if start + LANES == nb {
                    break;
                }
                b0 += LANES;
            }
        }
    }
}

simd::multiversion! {
    fn first_layer_f64(job: FirstLayer<'_, f64>) {
        first_layer_body(job)
    }
}

simd::multiversion! {
    fn first_layer_f32(job: FirstLayer<'_, f32>) {
        first_layer_body(job)
    }
}
