//! Shared helpers: seeded random chains and data, and a naive DeepSHAP to check the fast one.
#![allow(dead_code)]

use causarm_explain::{Activation, DenseChain, DenseLayer, Matrix};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn layer(rng: &mut ChaCha8Rng, inputs: usize, outputs: usize, act: Activation) -> DenseLayer {
    let a = (6.0 / (inputs + outputs) as f64).sqrt() * 1.3;
    let w = (0..inputs * outputs).map(|_| rng.random_range(-a..a)).collect();
    let b = (0..outputs).map(|_| rng.random_range(-0.3..0.3)).collect();
    DenseLayer::new(inputs, outputs, w, b, act).unwrap()
}

/// A chain through `widths` (inputs first) with the given activation per layer.
pub fn chain(seed: u64, widths: &[usize], acts: &[Activation]) -> DenseChain {
    assert_eq!(widths.len(), acts.len() + 1);
    let mut r = rng(seed);
    let layers = widths.windows(2).zip(acts).map(|(w, &a)| layer(&mut r, w[0], w[1], a)).collect();
    DenseChain::new(layers).unwrap()
}

/// A small forward model: tanh trunk, heads of tanh hidden units and linear outputs.
pub fn heads_model(seed: u64, inputs: usize, trunk: usize, hidden: usize, outs: &[usize]) -> DenseChain {
    let mut r = rng(seed);
    let t = vec![layer(&mut r, inputs, trunk, Activation::Tanh)];
    let heads = outs
        .iter()
        .map(|&k| vec![layer(&mut r, trunk, hidden, Activation::Tanh), layer(&mut r, hidden, k, Activation::Identity)])
        .collect();
    DenseChain::trunk_with_heads(t, heads).unwrap()
}

pub fn data(seed: u64, rows: usize, cols: usize) -> Matrix {
    let mut r = rng(seed);
    Matrix::new(rows, cols, (0..rows * cols).map(|_| r.random_range(-1.5..1.5)).collect()).unwrap()
}

/// DeepSHAP the slow, obvious way: per (row, background row, output) backpropagation of rescale
/// multipliers, then the mean. Returns `[row][input][output]`.
pub fn naive_deep_shap(chain: &DenseChain, rows: &Matrix, bg: &Matrix) -> Vec<f64> {
    let layers = chain.layers();
    let forward = |x: &[f64]| {
        let mut zs = Vec::new();
        let mut acts = vec![x.to_vec()];
        for l in layers {
            let a = acts.last().unwrap();
            let z: Vec<f64> = (0..l.outputs())
                .map(|o| l.bias()[o] + (0..l.inputs()).map(|i| l.weight(o, i) * a[i]).sum::<f64>())
                .collect();
            acts.push(z.iter().map(|&v| l.activation().apply(v)).collect());
            zs.push(z);
        }
        (zs, acts)
    };
    let (d, o) = (chain.n_inputs(), chain.n_outputs());
    let mut out = vec![0.0; rows.rows() * d * o];
    for r in 0..rows.rows() {
        let x = rows.row(r);
        let (zx, ax) = forward(x);
        for b in 0..bg.rows() {
            let (zb, ab) = forward(bg.row(b));
            let mult: Vec<Vec<f64>> = layers
                .iter()
                .enumerate()
                .map(|(l, layer)| {
                    (0..layer.outputs())
                        .map(|h| layer.activation().rescale(zx[l][h], zb[l][h], ax[l + 1][h], ab[l + 1][h]))
                        .collect()
                })
                .collect();
            for j in 0..o {
                let mut g: Vec<f64> = (0..o).map(|k| if k == j { mult[layers.len() - 1][j] } else { 0.0 }).collect();
                for l in (0..layers.len()).rev() {
                    let layer = &layers[l];
                    let mut gin: Vec<f64> = (0..layer.inputs())
                        .map(|i| (0..layer.outputs()).map(|k| layer.weight(k, i) * g[k]).sum())
                        .collect();
                    if l > 0 {
                        gin.iter_mut().zip(&mult[l - 1]).for_each(|(v, m)| *v *= m);
                    }
                    g = gin;
                }
                for i in 0..d {
                    out[(r * d + i) * o + j] += (x[i] - bg.get(b, i)) * g[i] / bg.rows() as f64;
                }
            }
        }
    }
    out
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}
