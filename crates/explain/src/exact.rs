//! Exact (interventional) Shapley values by enumerating every coalition: the test oracle.

use crate::attributions::Attributions;
use crate::error::{ExplainError, Result};
use crate::kernel::{check_background, mean_prediction, varying_features};
use crate::matrix::Matrix;
use crate::model::BatchModel;
use rayon::prelude::*;

/// The most varying features [`exact_shapley`] enumerates (2^20 coalitions, each a pass over the
/// background).
pub const MAX_EXACT_FEATURES: usize = 20;

/// Coalitions per task.
const BATCH_SETS: usize = 256;

/// Exact Shapley values of every row and output, in the interventional (baseline) form:
/// `v(S) = mean_b f(x_S, b_{not S})`, and `phi_i = sum_{S not containing i} |S|! (M-|S|-1)! / M!
/// (v(S + i) - v(S))` over the `M` features that vary against the background (the others get
/// zero, exactly as they would in the full sum).
pub fn exact_shapley<M: BatchModel + ?Sized>(model: &M, rows: &Matrix, background: &Matrix) -> Result<Attributions> {
    check_background(model, background)?;
    let (d, o) = (model.n_inputs(), model.n_outputs());
    if rows.cols() != d {
        return Err(ExplainError::FeatureCountMismatch { what: "rows", expected: d, got: rows.cols() });
    }
    rows.check_finite("rows")?;
    let base = mean_prediction(model, background);
    let per_row: Vec<(Vec<f64>, Vec<f64>)> = (0..rows.rows())
        .into_par_iter()
        .map(|r| exact_row(model, rows.row(r), background, &base))
        .collect::<Result<_>>()?;
    let mut values = Vec::with_capacity(rows.rows() * d * o);
    let mut predictions = Vec::with_capacity(rows.rows() * o);
    for (v, p) in per_row {
        values.extend_from_slice(&v);
        predictions.extend_from_slice(&p);
    }
    Attributions::new(rows.rows(), d, o, values, base, predictions)
}

fn exact_row<M: BatchModel + ?Sized>(
    model: &M,
    x: &[f64],
    background: &Matrix,
    base: &[f64],
) -> Result<(Vec<f64>, Vec<f64>)> {
    let (d, o) = (model.n_inputs(), model.n_outputs());
    let mut fx = vec![0.0; o];
    model.predict_batch(x, 1, &mut fx);
    let varying = varying_features(x, background);
    let m = varying.len();
    if m > MAX_EXACT_FEATURES {
        return Err(ExplainError::TooManyFeatures { features: m, max: MAX_EXACT_FEATURES });
    }
    let n_sets = 1usize << m;
    // v(S) for every subset S (bit k of the index: varying feature k takes x's value), in
    // parallel batches collected in order.
    let batches: Vec<usize> = (0..n_sets).step_by(BATCH_SETS).collect();
    let v: Vec<Vec<f64>> = batches
        .par_iter()
        .map(|&start| {
            let end = (start + BATCH_SETS).min(n_sets);
            let masks: Vec<bool> = (start..end).flat_map(|s| (0..m).map(move |k| s >> k & 1 == 1)).collect();
            let mut vals = vec![0.0; (end - start) * o];
            model.coalition_means(x, background, &varying, &masks, &mut vals);
            vals
        })
        .collect();
    let mut v: Vec<f64> = v.into_iter().flatten().collect();
    // The empty and full coalitions are, by definition, E[f(b)] and f(x); the same numbers as the
    // base values and predictions reported, so the efficiency property holds to rounding.
    v_fix(&mut v, base, &fx, o, n_sets);
    // Shapley weights |S|! (m - |S| - 1)! / m! by coalition size. The marginal differences are
    // summed per size first and weighted once per size, which keeps the rounding small.
    let weights: Vec<f64> = (0..m.max(1)).map(|s| 1.0 / (m as f64 * binom(m - 1, s))).collect();
    let mut phi = vec![0.0; d * o];
    let mut by_size = vec![0.0; m.max(1) * o];
    for (k, &f) in varying.iter().enumerate() {
        let bit = 1usize << k;
        by_size.fill(0.0);
        for s in (0..n_sets).filter(|s| s & bit == 0) {
            let size = (s as u64).count_ones() as usize;
            for j in 0..o {
                by_size[size * o + j] += v[(s | bit) * o + j] - v[s * o + j];
            }
        }
        for (size, w) in weights.iter().enumerate() {
            for j in 0..o {
                phi[f * o + j] += w * by_size[size * o + j];
            }
        }
    }
    Ok((phi, fx))
}

fn v_fix(v: &mut [f64], base: &[f64], fx: &[f64], o: usize, n_sets: usize) {
    v[..o].copy_from_slice(base);
    v[(n_sets - 1) * o..n_sets * o].copy_from_slice(fx);
}

fn binom(n: usize, k: usize) -> f64 {
    let k = k.min(n - k);
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}
