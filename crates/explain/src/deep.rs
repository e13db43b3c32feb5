//! DeepSHAP: DeepLIFT's rescale rule through a [`DenseChain`], averaged over a background sample.
//!
//! For a row `x` and a background row `b`, DeepLIFT gives every unit a multiplier
//! `m = (f(z_x) - f(z_b)) / (z_x - z_b)`, and the multiplier of input `i` for output `j` is the
//! chain rule over these: `C_b = W_L D_{L-1,b} W_{L-1} ... D_{1,b} W_1` (with `D = diag(m)`). The
//! attribution is `phi_j = mean_b (x - b) * C_b[j, :]`, exactly what shap's `DeepExplainer` averages.
//! Every pair's attributions sum to `f_j(x) - f_j(b)`, so their mean sums to
//! `f_j(x) - mean_b f_j(b)`.
//!
//! The work is organised so that it is matrix products over blocks of background rows: for a row
//! and a block of `n` background rows, the backward pass of output `j` is an `n x width` matrix
//! per layer, and outputs whose heads read the same units are stacked into one tall matrix. The
//! sparsity of the heads (output `j` only reads its head's units) is kept by tracking, per layer,
//! which units each output depends on. Each head (outputs reading the same units of the last
//! layer's input) runs down to the inputs on its own, so that a block's buffers stay in the L2
//! cache at blocks of ~150 rows; each task explains a chunk of rows against one block, so the
//! block's background activations are read from memory once per chunk rather than once per row.
//!
//! The work is bounded below by its multiply-adds: for a trunk of widths `w_1 .. w_k` and heads
//! of `h` units, each (row, background row) pair costs about
//! `outputs * (h * w_k + w_k * w_{k-1} + ... + w_1 * inputs)` of them (experiment 2's FM, trunk
//! 64-64, heads of 32, 31 inputs, 23 outputs: 0.19 M; at trunk 128-128 and heads of 64, 0.66 M),
//! all in `f64`.

use crate::attributions::Attributions;
use crate::error::{ExplainError, Result};
use crate::matrix::Matrix;
use crate::model::{Activation, DenseChain, RESCALE_EPS};
use crate::simd;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

/// Outputs that depend on the same units of one layer, processed as one stacked matrix.
#[derive(Debug)]
struct Group {
    /// The outputs, in the order of their row blocks.
    outputs: Vec<usize>,
    /// The units of this level the outputs depend on (sorted).
    support: Vec<usize>,
    /// `Some(start)` when `support` is the contiguous range `start..start + len`.
    contiguous: Option<usize>,
    /// The group one level down that these outputs join.
    parent: usize,
    /// Where this group's outputs start among the parent's outputs.
    parent_offset: usize,
    /// Level >= 1: `W_l[support, parent support]` (`|S| x |S'|`).
    w_sub: Mat<f64>,
    /// Top level: the last layer's weights `W_L[j, S]` of each output `j`, `|J| x |S|` row-major.
    w_last: Vec<f64>,
}

/// Which outputs depend on which units at every level (level 0 is the input, level `l` the output
/// of layer `l`), built once per chain.
#[derive(Debug)]
struct Plan {
    levels: Vec<Vec<Group>>,
}

fn support_of(layer: &crate::model::DenseLayer, rows: &[usize]) -> Vec<usize> {
    let mut used = vec![false; layer.inputs()];
    for &r in rows {
        for (i, u) in used.iter_mut().enumerate() {
            *u |= layer.weight(r, i) != 0.0;
        }
    }
    used.iter().enumerate().filter(|(_, u)| **u).map(|(i, _)| i).collect()
}

fn contiguous_start(s: &[usize]) -> Option<usize> {
    let first = *s.first()?;
    s.iter().enumerate().all(|(k, &v)| v == first + k).then_some(first)
}

fn submatrix(layer: &crate::model::DenseLayer, rows: &[usize], cols: &[usize]) -> Mat<f64> {
    Mat::from_fn(rows.len(), cols.len(), |r, c| layer.weight(rows[r], cols[c]))
}

/// The outputs of `chain` grouped by the units of the last layer's input they read (outputs that
/// read none are constant and left out).
fn top_groups(chain: &DenseChain) -> Vec<Vec<usize>> {
    let last = chain.layers().last().expect("non-empty chain");
    let mut groups: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    for j in 0..last.outputs() {
        let support = support_of(last, &[j]);
        if support.is_empty() {
            continue;
        }
        match groups.iter_mut().find(|(s, _)| *s == support) {
            Some((_, outputs)) => outputs.push(j),
            None => groups.push((support, vec![j])),
        }
    }
    groups.into_iter().map(|(_, outputs)| outputs).collect()
}

impl Plan {
    /// The plan for `outputs` of `chain` alone.
    fn new(chain: &DenseChain, outputs: &[usize]) -> Self {
        let layers = chain.layers();
        let depth = layers.len();
        let last = &layers[depth - 1];
        let mut levels: Vec<Vec<Group>> = (0..depth).map(|_| Vec::new()).collect();
        // Top level (depth - 1): outputs grouped by the units of the last layer's input they read.
        for &j in outputs {
            let support = support_of(last, &[j]);
            if support.is_empty() {
                continue; // a constant output: all its attributions are zero
            }
            match levels[depth - 1].iter_mut().find(|g| g.support == support) {
                Some(g) => g.outputs.push(j),
                None => levels[depth - 1].push(Group::new(vec![j], support)),
            }
        }
        // Lower levels: a group's parent support is what its units read through the layer below;
        // groups with equal parent supports merge.
        for l in (0..depth - 1).rev() {
            let layer = &layers[l]; // maps level l to level l + 1
            let (below, above) = levels.split_at_mut(l + 1);
            for g in above[0].iter_mut() {
                let support = support_of(layer, &g.support);
                let dst = &mut below[l];
                let p = match dst.iter().position(|p| p.support == support) {
                    Some(p) => p,
                    None => {
                        dst.push(Group::new(Vec::new(), support));
                        dst.len() - 1
                    }
                };
                g.parent = p;
                g.parent_offset = dst[p].outputs.len();
                dst[p].outputs.extend_from_slice(&g.outputs);
            }
        }
        // Weight blocks for the products.
        for l in 1..depth {
            let (below, above) = levels.split_at_mut(l);
            for g in above[0].iter_mut() {
                let parent_support = &below[l - 1][g.parent].support;
                g.w_sub = submatrix(&layers[l - 1], &g.support, parent_support);
                if l == depth - 1 {
                    g.w_last =
                        g.outputs.iter().flat_map(|&j| g.support.iter().map(move |&u| last.weight(j, u))).collect();
                }
            }
        }
        Self { levels }
    }
}

impl Group {
    fn new(outputs: Vec<usize>, support: Vec<usize>) -> Self {
        let contiguous = contiguous_start(&support);
        Self { outputs, support, contiguous, parent: 0, parent_offset: 0, w_sub: Mat::new(), w_last: Vec::new() }
    }
}

/// Column-major `rows x cols` storage whose columns are contiguous (faer's own `Mat` may pad them).
#[derive(Debug, Clone, Default)]
struct ColMajor {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl ColMajor {
    fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }
    fn col(&self, c: usize) -> &[f64] {
        &self.data[c * self.rows..(c + 1) * self.rows]
    }
    fn as_ref(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.data, self.rows, self.cols)
    }
    fn as_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_column_major_slice_mut(&mut self.data, self.rows, self.cols)
    }
}

/// Per-thread buffers for one block of background rows.
#[derive(Debug, Default)]
struct Scratch {
    /// Multipliers of each layer's units, `n x width` column-major (index `l - 1` for layer `l`).
    mult: Vec<Vec<f64>>,
    /// Per plan, level and group: the stacked backward matrices, `(n * |J|) x |S|` column-major.
    back: Vec<Vec<Vec<Vec<f64>>>>,
    /// `x - b` for the block, `n x inputs` column-major.
    delta: Vec<f64>,
    /// Gathered columns when a support is not contiguous.
    gather: Vec<f64>,
    /// `T = (R^1 (.) M^1)^T (x - b)`, `(|S1| * |J|) x |S0|` column-major.
    t: Vec<f64>,
    /// One input's attributions for a group's outputs.
    acc: Vec<f64>,
}

/// DeepSHAP for a [`DenseChain`] against a fixed background sample.
///
/// Construction runs the background through the chain once; [`DeepExplainer::explain`] then
/// explains any number of rows, every output at once, in parallel over rows and background blocks
/// (results are summed in a fixed order, so they do not depend on the thread count).
#[derive(Debug)]
pub struct DeepExplainer<'a> {
    chain: &'a DenseChain,
    /// One plan per group of outputs that read the same units of the last layer (a head): each is
    /// run down to the inputs on its own, so that its stacked buffers stay small enough for the
    /// cache at blocks of many background rows.
    plans: Vec<Plan>,
    /// Background inputs, `B x inputs` column-major.
    bg_x: ColMajor,
    /// Background pre-activations and activations per layer, `B x width` column-major.
    bg_z: Vec<ColMajor>,
    bg_a: Vec<ColMajor>,
    base_values: Vec<f64>,
    block: usize,
}

/// Rows explained together against each block of background rows.
const ROW_CHUNK: usize = 8;

/// Background rows per block: the widest head's stacked backward buffers of one block stay near
/// 2 MiB (with the block's background activations they stay in the L2 cache), but at least 32
/// rows so that the products stay efficient. On experiment 2's FM (146 rows) this was the fastest
/// per CPU second of 16 to 512 rows (measured: 22.8 G multiply-adds per CPU second at 128 rows,
/// 20.5 at 73, 17.4 at 32, 18.3 at 512).
fn default_block(plans: &[Plan]) -> usize {
    let per_row = |plan: &Plan| -> usize {
        let depth = plan.levels.len();
        let first = if depth > 2 { 1 } else { 0 };
        plan.levels[first.min(depth - 1)..depth.saturating_sub(1).max(first)]
            .iter()
            .flatten()
            .map(|g| g.outputs.len() * g.support.len())
            .sum()
    };
    let widest = plans.iter().map(per_row).max().unwrap_or(1);
    (256 * 1024 / widest.max(1)).clamp(32, 512)
}

impl<'a> DeepExplainer<'a> {
    /// Prepares DeepSHAP for `chain` with `background` (`B x n_inputs`, `B >= 1`) as the reference.
    pub fn new(chain: &'a DenseChain, background: &Matrix) -> Result<Self> {
        crate::kernel::check_background(chain, background)?;
        let nb = background.rows();
        let d = chain.n_inputs();
        let mut bg_x = ColMajor::zeros(nb, d);
        for r in 0..nb {
            for (c, &v) in background.row(r).iter().enumerate() {
                bg_x.data[c * nb + r] = v;
            }
        }
        let mut bg_z = Vec::new();
        let mut bg_a: Vec<ColMajor> = Vec::new();
        for (k, layer) in chain.layers().iter().enumerate() {
            let mut z = ColMajor::zeros(nb, layer.outputs());
            let input = if k == 0 { bg_x.as_ref() } else { bg_a[k - 1].as_ref() };
            chain.layer_forward(k, input, z.as_mut());
            let mut a = z.clone();
            simd::apply_in_place(layer.activation(), &mut a.data);
            bg_z.push(z);
            bg_a.push(a);
        }
        let out = bg_a.last().expect("non-empty chain");
        let base_values = (0..out.cols).map(|j| out.col(j).iter().sum::<f64>() / nb as f64).collect();
        let plans: Vec<Plan> = top_groups(chain).iter().map(|outputs| Plan::new(chain, outputs)).collect();
        let block = default_block(&plans);
        Ok(Self { chain, plans, bg_x, bg_z, bg_a, base_values, block })
    }

    /// Sets how many background rows one block (one task) processes; mainly for tuning.
    pub fn with_block_rows(mut self, rows: usize) -> Self {
        self.block = rows.max(1);
        self
    }

    /// The mean model output over the background, one value per output.
    pub fn base_values(&self) -> &[f64] {
        &self.base_values
    }

    /// DeepSHAP attributions of every row of `rows` (`N x n_inputs`) for every output.
    pub fn explain(&self, rows: &Matrix) -> Result<Attributions> {
        let chain = self.chain;
        let (d, o) = (chain.n_inputs(), chain.n_outputs());
        if rows.cols() != d {
            return Err(ExplainError::FeatureCountMismatch { what: "rows", expected: d, got: rows.cols() });
        }
        rows.check_finite("rows")?;
        let nb = self.bg_x.rows;
        let blocks: Vec<(usize, usize)> = (0..nb).step_by(self.block).map(|s| (s, self.block.min(nb - s))).collect();
        // Tasks are (chunk of rows, block of background rows): a block's background activations
        // are read once from memory for the whole chunk (reading them for every row made the
        // multipliers memory-bound).
        let row_chunks: Vec<Vec<usize>> =
            (0..rows.rows()).collect::<Vec<_>>().chunks(ROW_CHUNK).map(<[usize]>::to_vec).collect();
        let per_row: Vec<(Vec<f64>, Vec<f64>)> = row_chunks
            .into_par_iter()
            .flat_map_iter(|chunk| {
                let forward: Vec<_> = chunk.iter().map(|&r| self.forward_row(rows.row(r))).collect();
                let partials: Vec<Vec<f64>> = blocks
                    .par_iter()
                    .map_init(Scratch::default, |s, &(start, n)| {
                        let mut phi = vec![0.0; chunk.len() * o * d];
                        for ((&r, (zx, ax)), out) in chunk.iter().zip(&forward).zip(phi.chunks_exact_mut(o * d)) {
                            self.block_phi(rows.row(r), zx, ax, start, n, s, out);
                        }
                        phi
                    })
                    .collect();
                // Fixed summation order over blocks: the result does not depend on scheduling.
                let mut phi = vec![0.0; chunk.len() * o * d];
                for p in &partials {
                    phi.iter_mut().zip(p).for_each(|(a, b)| *a += b);
                }
                // Transpose [output][input] to [input][output] and take the mean over the background.
                phi.chunks_exact(o * d)
                    .zip(forward)
                    .map(|(phi, (_, ax))| {
                        let mut out = vec![0.0; d * o];
                        for j in 0..o {
                            for i in 0..d {
                                out[i * o + j] = phi[j * d + i] / nb as f64;
                            }
                        }
                        (out, ax.last().expect("non-empty").clone())
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        Attributions::from_rows(d, o, per_row, self.base_values.clone())
    }

    /// Pre-activations and activations of every layer for one row.
    fn forward_row(&self, x: &[f64]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut zs: Vec<Vec<f64>> = Vec::new();
        let mut acts: Vec<Vec<f64>> = Vec::new();
        for (k, layer) in self.chain.layers().iter().enumerate() {
            let mut z = vec![0.0; layer.outputs()];
            let input = if k == 0 { x } else { &acts[k - 1] };
            self.chain.layer_forward(
                k,
                MatRef::from_row_major_slice(input, 1, layer.inputs()),
                MatMut::from_row_major_slice_mut(&mut z, 1, layer.outputs()),
            );
            let mut a = z.clone();
            simd::apply_in_place(layer.activation(), &mut a);
            zs.push(z);
            acts.push(a);
        }
        (zs, acts)
    }

    /// Adds the sum over background rows `start..start + n` of `(x - b) * C_b` to `phi`
    /// (`[output][input]`).
    #[allow(clippy::too_many_arguments)]
    fn block_phi(
        &self,
        x: &[f64],
        zx: &[Vec<f64>],
        ax: &[Vec<f64>],
        start: usize,
        n: usize,
        s: &mut Scratch,
        phi: &mut [f64],
    ) {
        let layers = self.chain.layers();
        let depth = layers.len();
        let d = self.chain.n_inputs();

        // Multipliers of every layer's units for this block.
        s.mult.resize_with(depth, Vec::new);
        for (l, layer) in layers.iter().enumerate() {
            let w = layer.outputs();
            let m = &mut s.mult[l];
            m.resize(n * w, 0.0);
            let (bz, ba) = (&self.bg_z[l], &self.bg_a[l]);
            for h in 0..w {
                let col = &mut m[h * n..(h + 1) * n];
                rescale_column(
                    layer.activation(),
                    zx[l][h],
                    ax[l][h],
                    &bz.col(h)[start..start + n],
                    &ba.col(h)[start..start + n],
                    col,
                );
            }
        }
        // x - b for the block.
        s.delta.resize(n * d, 0.0);
        for (i, &xi) in x.iter().enumerate() {
            let bcol = &self.bg_x.col(i)[start..start + n];
            for (dst, &b) in s.delta[i * n..(i + 1) * n].iter_mut().zip(bcol) {
                *dst = xi - b;
            }
        }

        s.back.resize_with(self.plans.len(), Vec::new);
        for p in 0..self.plans.len() {
            self.backward(p, n, s, phi);
        }
    }

    /// Adds the block's `sum_b (x - b) * C_b` of `plan`'s outputs to `phi` (`[output][input]`),
    /// from the multipliers and `x - b` in `s`.
    fn backward(&self, p: usize, n: usize, s: &mut Scratch, phi: &mut [f64]) {
        let plan = &self.plans[p];
        let Scratch { mult, back, delta, gather, t, acc } = s;
        let (mult, delta) = (&*mult, &*delta);
        let back = &mut back[p];
        let layers = self.chain.layers();
        let depth = layers.len();
        let d = self.chain.n_inputs();
        let levels = &plan.levels;
        if depth == 1 {
            // One layer: C_b[j, i] = m_b[j] W[j, i].
            let mult = &mult[0];
            for g in &levels[0] {
                for &j in &g.outputs {
                    let mj = &mult[j * n..(j + 1) * n];
                    for &i in &g.support {
                        let di = &delta[i * n..(i + 1) * n];
                        phi[j * d + i] += layers[0].weight(j, i) * dot(mj, di);
                    }
                }
            }
            return;
        }

        // Stacked backward buffers for levels 0..depth-2 (level 0 only with two layers: deeper
        // chains contract level 1 with the inputs directly).
        back.resize_with(depth - 1, Vec::new);
        for (l, groups) in levels[..depth - 1].iter().enumerate() {
            if l == 0 && depth > 2 {
                continue;
            }
            back[l].resize_with(groups.len(), Vec::new);
            for (g, grp) in groups.iter().enumerate() {
                back[l][g].resize(n * grp.outputs.len() * grp.support.len(), 0.0);
            }
        }

        // Top: R^{L-2}_j = (diag(m^L_j) M^{L-1}[:, S] diag(W_L[j, S])) W_{L-1}[S, S'], every output
        // of the group stacked into one product that writes the parent's rows of those outputs.
        let top_level = depth - 1;
        let out_act = layers[depth - 1].activation();
        for grp in &levels[top_level] {
            let below = &mult[top_level - 1];
            let (nj, sl) = (grp.outputs.len(), grp.support.len());
            let lhs = grown(gather, nj * n * sl);
            for (c, &u) in grp.support.iter().enumerate() {
                let m = &below[u * n..(u + 1) * n];
                for (k, &j) in grp.outputs.iter().enumerate() {
                    let dst = &mut lhs[(c * nj + k) * n..(c * nj + k + 1) * n];
                    let w = grp.w_last[k * sl + c];
                    if out_act == Activation::Identity {
                        dst.iter_mut().zip(m).for_each(|(v, m)| *v = m * w);
                    } else {
                        let mj = &mult[depth - 1][j * n..(j + 1) * n];
                        dst.iter_mut().zip(m).zip(mj).for_each(|((v, m), mj)| *v = m * w * mj);
                    }
                }
            }
            let lhs = MatRef::from_column_major_slice(lhs, nj * n, sl);
            let parent = &levels[top_level - 1][grp.parent];
            let pw = parent.support.len();
            let pbuf = &mut back[top_level - 1][grp.parent];
            let mut pmat = MatMut::from_column_major_slice_mut(pbuf, n * parent.outputs.len(), pw);
            let dst = pmat.as_mut().submatrix_mut(grp.parent_offset * n, 0, nj * n, pw);
            matmul(dst, Accum::Replace, lhs, grp.w_sub.as_ref(), 1.0, Par::Seq);
        }

        // Middle levels: R^{l-1} = (R^l (.) M^l[:, S]) W_l[S, S'], for l = L-2 down to 2.
        for l in (2..top_level).rev() {
            let (below, here) = back.split_at_mut(l);
            for (g, grp) in levels[l].iter().enumerate() {
                let rows_here = n * grp.outputs.len();
                let buf = &mut here[0][g];
                apply_multipliers(layers[l - 1].activation(), &mult[l - 1], &grp.support, n, buf);
                let lhs = MatRef::from_column_major_slice(buf, rows_here, grp.support.len());
                let parent = &levels[l - 1][grp.parent];
                let mut pmat = MatMut::from_column_major_slice_mut(
                    &mut below[l - 1][grp.parent],
                    n * parent.outputs.len(),
                    parent.support.len(),
                );
                let dst = pmat.as_mut().submatrix_mut(grp.parent_offset * n, 0, rows_here, parent.support.len());
                matmul(dst, Accum::Replace, lhs, grp.w_sub.as_ref(), 1.0, Par::Seq);
            }
        }

        if top_level == 1 {
            // Two layers: the top step wrote R^0; phi_j[i] += sum_b (x_i - b_i) R^0_j[b, i].
            for (g, grp) in levels[0].iter().enumerate() {
                let buf = &back[0][g];
                let rows_here = n * grp.outputs.len();
                for (k, &i) in grp.support.iter().enumerate() {
                    let di = &delta[i * n..(i + 1) * n];
                    let col = &buf[k * rows_here..(k + 1) * rows_here];
                    for (p, &j) in grp.outputs.iter().enumerate() {
                        phi[j * d + i] += dot(&col[p * n..(p + 1) * n], di);
                    }
                }
            }
            return;
        }

        // Level 1 to the inputs, contracted over the block first:
        //   phi_j[i] += sum_h W_1[h, i] T_j[h, i],  T_j = (R^1_j (.) M^1)^T (x - b).
        // T is one product with the block's background rows as the inner dimension, and the stacked
        // buffer, read row-major, is exactly the (unit, output) x row matrix it needs.
        for (g, grp) in levels[1].iter().enumerate() {
            let nj = grp.outputs.len();
            let buf = &mut back[1][g];
            apply_multipliers(layers[0].activation(), &mult[0], &grp.support, n, buf);
            let x_mat = MatRef::from_row_major_slice(buf, grp.support.len() * nj, n);
            let parent = &levels[0][grp.parent];
            let s0 = &parent.support;
            let delta_mat = match parent.contiguous {
                Some(c) => MatRef::from_column_major_slice(&delta[c * n..(c + s0.len()) * n], n, s0.len()),
                None => {
                    let g = grown(gather, n * s0.len());
                    for (k, &u) in s0.iter().enumerate() {
                        g[k * n..(k + 1) * n].copy_from_slice(&delta[u * n..(u + 1) * n]);
                    }
                    MatRef::from_column_major_slice(g, n, s0.len())
                }
            };
            let t_rows = grp.support.len() * nj;
            let t = grown(t, t_rows * s0.len());
            matmul(
                MatMut::from_column_major_slice_mut(t, t_rows, s0.len()),
                Accum::Replace,
                x_mat,
                delta_mat,
                1.0,
                Par::Seq,
            );
            let acc = grown(acc, nj);
            for (c, &i) in s0.iter().enumerate() {
                contract(&t[c * t_rows..(c + 1) * t_rows], grp.w_sub.col_as_slice(c), acc);
                for (k, &j) in grp.outputs.iter().enumerate() {
                    phi[j * d + i] += acc[k];
                }
            }
        }
    }
}

/// The first `len` elements of `v`, which grows (zero-filled) when shorter: buffers of the
/// plans' different sizes are reused without being cleared.
fn grown(v: &mut Vec<f64>, len: usize) -> &mut [f64] {
    if v.len() < len {
        v.resize(len, 0.0);
    }
    &mut v[..len]
}

/// `R (.) M[:, S]` in place, for every output's row block of the stacked buffer.
fn apply_multipliers(act: Activation, mult: &[f64], support: &[usize], n: usize, buf: &mut [f64]) {
    if act != Activation::Identity {
        scale_blocks(mult, support, n, buf);
    }
}

simd::multiversion! {
    fn scale_blocks(mult: &[f64], support: &[usize], n: usize, buf: &mut [f64]) {
        let rows = buf.len() / support.len().max(1);
        for (k, &u) in support.iter().enumerate() {
            let m = &mult[u * n..(u + 1) * n];
            for blk in buf[k * rows..(k + 1) * rows].chunks_exact_mut(n) {
                blk.iter_mut().zip(m).for_each(|(v, m)| *v *= m);
            }
        }
    }
}

simd::multiversion! {
    /// `acc[p] = sum_h w[h] t[h * |J| + p]`: one input column of `T` contracted with `W_1`.
    fn contract(t: &[f64], w: &[f64], acc: &mut [f64]) {
        acc.fill(0.0);
        for (th, &wh) in t.chunks_exact(acc.len()).zip(w) {
            acc.iter_mut().zip(th).for_each(|(a, v)| *a += wh * v);
        }
    }
}

simd::multiversion! {
    /// `(ax - ab) / (zx - zb)` elementwise, the division by Newton steps (a tenth of the whole
    /// run was vector division). Where `zx - zb` is zero or tiny the result is meaningless and
    /// [`rescale_column`] replaces it.
    fn quotients(ax: f64, zx: f64, zb: &[f64], ab: &[f64], out: &mut [f64]) {
        for ((m, &z), &a) in out.iter_mut().zip(zb).zip(ab) {
            let d = zx - z;
            *m = (ax - a) * simd::recip(d.abs().max(f64::MIN_POSITIVE)).copysign(d);
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Four partial sums: lets the compiler vectorise without reassociating one long sum.
    let mut acc = [0.0f64; 4];
    let (ca, ra) = a.split_at(a.len() / 4 * 4);
    let (cb, rb) = b.split_at(ca.len());
    for (x, y) in ca.chunks_exact(4).zip(cb.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Rescale multipliers of one unit against a block of background rows.
fn rescale_column(act: Activation, zx: f64, ax: f64, zb: &[f64], ab: &[f64], out: &mut [f64]) {
    if act == Activation::Identity {
        out.fill(1.0);
        return;
    }
    quotients(ax, zx, zb, ab, out);
    // Rare near-equal pre-activations: the quotient lost its digits (or is 0/0); use f' there.
    for ((m, &z), &a) in out.iter_mut().zip(zb).zip(ab) {
        if (zx - z).abs() <= RESCALE_EPS {
            *m = act.rescale(zx, z, ax, a);
        }
    }
}
