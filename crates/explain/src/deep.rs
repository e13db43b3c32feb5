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
//!
//! This module holds the explainer's public type, its construction (the background run through
//! the chain once) and the batching of rows and background blocks; the sparsity plan is in
//! `plan`, one block's multipliers and backward pass in `block`, the rescale rule's kernels in
//! `rescale`, and the buffers in `buffers`.

use crate::attributions::Attributions;
use crate::error::{ExplainError, Result};
use crate::matrix::Matrix;
use crate::model::DenseChain;
use crate::simd;
use faer::{MatMut, MatRef};
use rayon::prelude::*;

mod block;
mod buffers;
mod plan;
mod rescale;
use buffers::{ColMajor, Scratch};
use plan::{Plan, top_groups};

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
/// rows so that the products stay efficient (`benches/explain.rs` times the explainer).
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
}
