//! KernelSHAP, following Python shap's `KernelExplainer` step by step.
//!
//! Per row: the features that differ from some background row are the players (the others get
//! zero); coalition sizes are enumerated completely, smallest and largest first, while the budget
//! covers a size's expected share of the Shapley kernel weight; the rest of the budget is sampled
//! in complementary pairs, repeated draws adding to a coalition's weight. Each coalition's value
//! is the mean model output over the background with the coalition's features taken from the row.
//! One feature is eliminated through the efficiency constraint, so the attributions sum exactly to
//! `f(x) - E[f(background)]`, and the rest solve a weighted least-squares problem. Unlike shap's
//! `l1_reg="auto"`, no feature selection is done: every varying feature gets its estimate.

use crate::attributions::Attributions;
use crate::error::{ExplainError, Result};
use crate::matrix::Matrix;
use crate::model::BatchModel;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::HashMap;

/// Settings of [`KernelExplainer::explain`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KernelOptions {
    /// Coalitions per row; `None` is shap's `"auto"`, `2 * M + 2048` for `M` varying features.
    /// Capped at `2^M - 2` (every coalition), which makes the result exact.
    pub n_samples: Option<usize>,
    /// Seed of the coalition sampling; row `r` uses stream `r` of it, so results do not depend on
    /// the thread count.
    pub seed: u64,
}

/// KernelSHAP for any [`BatchModel`] against a background sample.
#[derive(Debug)]
pub struct KernelExplainer<'m, M: ?Sized> {
    model: &'m M,
    background: Matrix,
    base_values: Vec<f64>,
}

impl<'m, M: BatchModel + ?Sized> KernelExplainer<'m, M> {
    /// Prepares KernelSHAP for `model` with `background` (`B x n_inputs`, `B >= 1`).
    pub fn new(model: &'m M, background: &Matrix) -> Result<Self> {
        check_background(model, background)?;
        let base_values = mean_prediction(model, background);
        Ok(Self { model, background: background.clone(), base_values })
    }

    /// Mean model output over the background, per output.
    pub fn base_values(&self) -> &[f64] {
        &self.base_values
    }

    /// KernelSHAP attributions of every row of `rows` for every output.
    pub fn explain(&self, rows: &Matrix, options: &KernelOptions) -> Result<Attributions> {
        let (d, o) = (self.model.n_inputs(), self.model.n_outputs());
        if rows.cols() != d {
            return Err(ExplainError::FeatureCountMismatch { what: "rows", expected: d, got: rows.cols() });
        }
        rows.check_finite("rows")?;
        if options.n_samples == Some(0) {
            return Err(ExplainError::InvalidArgument("n_samples must be positive".into()));
        }
        let per_row: Vec<(Vec<f64>, Vec<f64>)> =
            (0..rows.rows()).into_par_iter().map(|r| self.explain_row(rows.row(r), r as u64, options)).collect();
        Attributions::from_rows(d, o, per_row, self.base_values.clone())
    }

    /// `([input][output] attributions, f(x))` of one row.
    fn explain_row(&self, x: &[f64], stream: u64, options: &KernelOptions) -> (Vec<f64>, Vec<f64>) {
        let (d, o) = (self.model.n_inputs(), self.model.n_outputs());
        let mut fx = vec![0.0; o];
        self.model.predict_batch(x, 1, &mut fx);
        let mut phi = vec![0.0; d * o];
        let varying = varying_features(x, &self.background);
        let m = varying.len();
        if m == 0 {
            return (phi, fx);
        }
        if m == 1 {
            for j in 0..o {
                phi[varying[0] * o + j] = fx[j] - self.base_values[j];
            }
            return (phi, fx);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        rng.set_stream(stream);
        let budget = options.n_samples.unwrap_or(2 * m + 2048);
        let coalitions = sample_coalitions(m, budget, &mut rng);
        let ey = coalition_values(self.model, x, &self.background, &varying, &coalitions.masks);
        let w = solve(m, &coalitions, &ey, &fx, &self.base_values, o);
        for (k, &f) in varying.iter().enumerate() {
            for j in 0..o {
                phi[f * o + j] = w[k * o + j];
            }
        }
        (phi, fx)
    }
}

pub(crate) fn check_background<M: BatchModel + ?Sized>(model: &M, background: &Matrix) -> Result<()> {
    if background.rows() == 0 {
        return Err(ExplainError::EmptyBackground);
    }
    if background.cols() != model.n_inputs() {
        return Err(ExplainError::FeatureCountMismatch {
            what: "background",
            expected: model.n_inputs(),
            got: background.cols(),
        });
    }
    background.check_finite("background")
}

pub(crate) fn mean_prediction<M: BatchModel + ?Sized>(model: &M, background: &Matrix) -> Vec<f64> {
    let o = model.n_outputs();
    let mut out = vec![0.0; background.rows() * o];
    model.predict_batch(background.as_slice(), background.rows(), &mut out);
    let mut mean = vec![0.0; o];
    for r in out.chunks_exact(o) {
        mean.iter_mut().zip(r).for_each(|(m, v)| *m += v);
    }
    mean.iter_mut().for_each(|m| *m /= background.rows() as f64);
    mean
}

/// Features whose value differs from at least one background row (numpy's `isclose` tolerances,
/// as shap uses): only these can contribute.
pub(crate) fn varying_features(x: &[f64], background: &Matrix) -> Vec<usize> {
    (0..x.len())
        .filter(|&i| {
            (0..background.rows()).any(|r| {
                let b = background.get(r, i);
                (x[i] - b).abs() > 1e-8 + 1e-5 * b.abs()
            })
        })
        .collect()
}

/// The coalitions of one row: masks over the `m` varying features and their kernel weights.
#[derive(Debug, Clone)]
pub(crate) struct Coalitions {
    /// `[coalition][feature]`, 1 where the feature takes the row's value.
    pub(crate) masks: Vec<Vec<bool>>,
    pub(crate) weights: Vec<f64>,
}

fn binom(n: usize, k: usize) -> f64 {
    let k = k.min(n - k);
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// Visits every `k`-subset of `0..m` in lexicographic order (as `itertools.combinations`).
fn for_each_combination(m: usize, k: usize, mut f: impl FnMut(&[usize])) {
    let mut idx: Vec<usize> = (0..k).collect();
    loop {
        f(&idx);
        let mut i = k;
        loop {
            if i == 0 {
                return;
            }
            i -= 1;
            if idx[i] != i + m - k {
                break;
            }
            if i == 0 {
                return;
            }
        }
        if idx[i] == i + m - k {
            return;
        }
        idx[i] += 1;
        for j in i + 1..k {
            idx[j] = idx[j - 1] + 1;
        }
    }
}

/// shap's `KernelExplainer.explain` coalition scheme for `m >= 2` features and `budget` samples.
pub(crate) fn sample_coalitions(m: usize, budget: usize, rng: &mut impl Rng) -> Coalitions {
    let max_samples = if m <= 30 { (1usize << m) - 2 } else { usize::MAX };
    let n_samples = budget.min(max_samples);
    let num_subset_sizes = (m - 1).div_ceil(2);
    let num_paired = (m - 1) / 2;
    let mut weight_vector: Vec<f64> =
        (1..=num_subset_sizes).map(|s| (m as f64 - 1.0) / (s as f64 * (m - s) as f64)).collect();
    for w in weight_vector.iter_mut().take(num_paired) {
        *w *= 2.0;
    }
    let total: f64 = weight_vector.iter().sum();
    weight_vector.iter_mut().for_each(|w| *w /= total);

    let mut out = Coalitions { masks: Vec::new(), weights: Vec::new() };
    let mut num_full = 0;
    let mut samples_left = n_samples as f64;
    let mut remaining = weight_vector.clone();
    for size in 1..=num_subset_sizes {
        let paired = size <= num_paired;
        let mut nsubsets = binom(m, size);
        if paired {
            nsubsets *= 2.0;
        }
        if samples_left * remaining[size - 1] / nsubsets < 1.0 - 1e-8 {
            break;
        }
        num_full += 1;
        samples_left -= nsubsets;
        if remaining[size - 1] < 1.0 {
            let r = remaining[size - 1];
            remaining.iter_mut().for_each(|w| *w /= 1.0 - r);
        }
        let mut w = weight_vector[size - 1] / binom(m, size);
        if paired {
            w /= 2.0;
        }
        for_each_combination(m, size, |inds| {
            let mut mask = vec![false; m];
            inds.iter().for_each(|&i| mask[i] = true);
            // shap's order: the subset, then its complement.
            let complement: Vec<bool> = mask.iter().map(|b| !b).collect();
            out.masks.push(mask);
            out.weights.push(w);
            if paired {
                out.masks.push(complement);
                out.weights.push(w);
            }
        });
    }
    let n_fixed = out.masks.len();
    let mut samples_left = n_samples.saturating_sub(n_fixed);
    if num_full != num_subset_sizes && samples_left > 0 {
        let mut rw = weight_vector.clone();
        for w in rw.iter_mut().take(num_paired) {
            *w /= 2.0; // each draw below adds two samples
        }
        let rw = &rw[num_full..];
        let total: f64 = rw.iter().sum();
        let cumulative: Vec<f64> = rw
            .iter()
            .scan(0.0, |acc, w| {
                *acc += w / total;
                Some(*acc)
            })
            .collect();
        let mut used: HashMap<Vec<bool>, usize> = HashMap::new();
        let mut perm: Vec<usize> = (0..m).collect();
        let draws = 4 * samples_left;
        for _ in 0..draws {
            if samples_left == 0 {
                break;
            }
            let u: f64 = rng.random();
            let ind = cumulative.iter().position(|&c| u < c).unwrap_or(cumulative.len() - 1);
            let size = ind + num_full + 1;
            // A uniformly random subset of `size` features: partial Fisher-Yates shuffle.
            for i in 0..size {
                let j = rng.random_range(i..m);
                perm.swap(i, j);
            }
            let mut mask = vec![false; m];
            perm[..size].iter().for_each(|&i| mask[i] = true);
            let paired = size <= num_paired;
            let new_sample = !used.contains_key(&mask);
            let at = if new_sample {
                used.insert(mask.clone(), out.masks.len());
                out.masks.push(mask.clone());
                out.weights.push(1.0);
                samples_left -= 1;
                None
            } else {
                let at = used[&mask];
                out.weights[at] += 1.0;
                Some(at)
            };
            if samples_left > 0 && paired {
                match at {
                    None => {
                        out.masks.push(mask.iter().map(|b| !b).collect());
                        out.weights.push(1.0);
                        samples_left -= 1;
                    }
                    // The complement was stored right after the subset.
                    Some(at) => out.weights[at + 1] += 1.0,
                }
            }
        }
        let weight_left: f64 = weight_vector[num_full..].iter().sum();
        let sampled: f64 = out.weights[n_fixed..].iter().sum();
        if sampled > 0.0 {
            out.weights[n_fixed..].iter_mut().for_each(|w| *w *= weight_left / sampled);
        }
    }
    out
}

/// Mean model output over the background for each coalition, `[coalition][output]`.
fn coalition_values<M: BatchModel + ?Sized>(
    model: &M,
    x: &[f64],
    background: &Matrix,
    varying: &[usize],
    masks: &[Vec<bool>],
) -> Vec<f64> {
    let flat: Vec<bool> = masks.iter().flatten().copied().collect();
    let mut ey = vec![0.0; masks.len() * model.n_outputs()];
    model.coalition_means(x, background, varying, &flat, &mut ey);
    ey
}

/// shap's `solve`: eliminate the last feature through the efficiency constraint, then weighted
/// least squares for the others, all outputs at once. Returns `[feature][output]`.
fn solve(m: usize, c: &Coalitions, ey: &[f64], fx: &[f64], fnull: &[f64], o: usize) -> Vec<f64> {
    let k = c.masks.len();
    let last = m - 1;
    // Z = mask[:, :-1] - mask[:, -1], Y = ey - fnull - mask[:, -1] * (fx - fnull).
    let z = Mat::from_fn(k, last, |r, f| f64::from(u8::from(c.masks[r][f])) - f64::from(u8::from(c.masks[r][last])));
    let y = Mat::from_fn(k, o, |r, j| {
        ey[r * o + j] - fnull[j] - f64::from(u8::from(c.masks[r][last])) * (fx[j] - fnull[j])
    });
    let wz = Mat::from_fn(k, last, |r, f| c.weights[r] * z[(r, f)]);
    let mut a = Mat::<f64>::zeros(last, last);
    matmul(a.as_mut(), Accum::Replace, wz.transpose(), z.as_ref(), 1.0, Par::Seq);
    let mut rhs = Mat::<f64>::zeros(last, o);
    matmul(rhs.as_mut(), Accum::Replace, wz.transpose(), y.as_ref(), 1.0, Par::Seq);
    let w = match a.llt(Side::Lower) {
        Ok(llt) => llt.solve(rhs.as_ref()),
        // Too few distinct coalitions for a full-rank system: shap falls back to the pseudo-inverse.
        Err(_) => pinv_solve(a.as_ref(), rhs.as_ref()),
    };
    let mut out = vec![0.0; m * o];
    for j in 0..o {
        let mut s = 0.0;
        for f in 0..last {
            out[f * o + j] = w[(f, j)];
            s += w[(f, j)];
        }
        out[last * o + j] = (fx[j] - fnull[j]) - s;
    }
    out
}

fn pinv_solve(a: MatRef<'_, f64>, rhs: MatRef<'_, f64>) -> Mat<f64> {
    let pinv = match a.self_adjoint_eigen(Side::Lower) {
        Ok(e) => e.pseudoinverse(),
        Err(_) => Mat::zeros(a.ncols(), a.nrows()),
    };
    let mut w = Mat::zeros(a.ncols(), rhs.ncols());
    matmul(w.as_mut(), Accum::Replace, pinv.as_ref(), rhs, 1.0, Par::Seq);
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coalition_scheme_matches_shap() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // 31 features, shap's default budget: sizes 1 and 30 enumerated (62), the rest sampled.
        let c = sample_coalitions(31, 2 * 31 + 2048, &mut rng);
        assert_eq!(c.masks.len(), 2110);
        let sizes: Vec<usize> = c.masks.iter().map(|m| m.iter().filter(|&&b| b).count()).collect();
        assert!(sizes[..62].iter().all(|&s| s == 1 || s == 30));
        assert!(sizes[62..].iter().all(|&s| (2..=29).contains(&s)));
        // Pairs: every sampled subset is followed by its complement.
        for k in (62..2110).step_by(2) {
            assert!(c.masks[k].iter().zip(&c.masks[k + 1]).all(|(a, b)| a != b));
        }
        assert!((c.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // No coalition twice.
        let unique: std::collections::HashSet<&Vec<bool>> = c.masks.iter().collect();
        assert_eq!(unique.len(), c.masks.len());
        // A budget covering every coalition enumerates them all, with Shapley-kernel weights.
        for m in 2..=9 {
            let c = sample_coalitions(m, 10_000, &mut rng);
            assert_eq!(c.masks.len(), (1 << m) - 2, "m = {m}");
            let unique: std::collections::HashSet<&Vec<bool>> = c.masks.iter().collect();
            assert_eq!(unique.len(), c.masks.len());
            for (mask, &w) in c.masks.iter().zip(&c.weights) {
                let s = mask.iter().filter(|&&b| b).count();
                let kernel = (m - 1) as f64 / (binom(m, s) * (s * (m - s)) as f64);
                let k0 = (m - 1) as f64 / (m as f64 * (m - 1) as f64);
                assert!((w / c.weights[0] - kernel / k0).abs() < 1e-9, "m {m} size {s}");
            }
        }
    }

    #[test]
    fn combinations_in_lexicographic_order() {
        let mut seen = Vec::new();
        for_each_combination(4, 2, |c| seen.push(c.to_vec()));
        assert_eq!(seen, vec![vec![0, 1], vec![0, 2], vec![0, 3], vec![1, 2], vec![1, 3], vec![2, 3]]);
        let mut n = 0;
        for_each_combination(5, 5, |_| n += 1);
        assert_eq!(n, 1);
    }
}
