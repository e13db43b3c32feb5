//! `cargo bench -p causarm-explain --bench explain`: DeepSHAP and KernelSHAP on MLPs shaped like
//! the thesis's experiment-2 forward model, each beside the plain forward passes of the same work.
//!
//! Set `CAUSARM_BENCH_QUICK=1` to skip the 10,000-row backgrounds of the wide model.

use causarm_explain::{
    Activation, BatchModel, DeepExplainer, DenseChain, DenseLayer, KernelExplainer, KernelOptions, Matrix,
    heat_map_agreement,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

const INPUTS: usize = 31;
const HEAD_OUTPUTS: [usize; 7] = [3, 3, 3, 7, 3, 3, 1];
const HEAD_HIDDEN: usize = 20;
const ROWS: usize = 200;

fn layer(rng: &mut ChaCha8Rng, inputs: usize, outputs: usize, act: Activation) -> DenseLayer {
    // Glorot-uniform weights keep tanh units out of saturation, like a trained network's.
    let a = (6.0 / (inputs + outputs) as f64).sqrt();
    let w = (0..inputs * outputs).map(|_| rng.random_range(-a..a)).collect();
    let b = (0..outputs).map(|_| rng.random_range(-0.1..0.1)).collect();
    DenseLayer::new(inputs, outputs, w, b, act).expect("valid layer")
}

/// Trunk of tanh layers, then seven heads (tanh 20, linear output) summing to 23 outputs.
fn forward_model(trunk: &[usize], seed: u64) -> DenseChain {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut layers = Vec::new();
    let mut width = INPUTS;
    for &w in trunk {
        layers.push(layer(&mut rng, width, w, Activation::Tanh));
        width = w;
    }
    let heads = HEAD_OUTPUTS
        .iter()
        .map(|&k| {
            vec![layer(&mut rng, width, HEAD_HIDDEN, Activation::Tanh), layer(&mut rng, HEAD_HIDDEN, k, Activation::Identity)]
        })
        .collect();
    DenseChain::trunk_with_heads(layers, heads).expect("valid chain")
}

fn data(rows: usize, seed: u64) -> Matrix {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let v = (0..rows * INPUTS).map(|_| rng.random_range(-1.0..1.0)).collect();
    Matrix::new(rows, INPUTS, v).expect("shape")
}

/// Plain forward passes of `rows` rows per task, `tasks` tasks in parallel (the baseline).
fn forward_passes(model: &DenseChain, tasks: usize, rows_per_task: usize) -> f64 {
    let block = 2048.min(rows_per_task);
    let input = data(block, 99);
    let t = Instant::now();
    let sink: f64 = (0..tasks)
        .into_par_iter()
        .map(|_| {
            let mut out = vec![0.0; block * model.n_outputs()];
            let mut left = rows_per_task;
            let mut acc = 0.0;
            while left > 0 {
                let n = block.min(left);
                model.predict_batch(&input.as_slice()[..n * INPUTS], n, &mut out[..n * model.n_outputs()]);
                acc += out[0];
                left -= n;
            }
            acc
        })
        .sum();
    std::hint::black_box(sink);
    t.elapsed().as_secs_f64()
}

fn deep_case(name: &str, model: &DenseChain, rows: &Matrix, bg_rows: usize) {
    let background = data(bg_rows, 7);
    let t = Instant::now();
    let explainer = DeepExplainer::new(model, &background).expect("explainer");
    let phi = explainer.explain(rows).expect("explain");
    let secs = t.elapsed().as_secs_f64();
    let base = forward_passes(model, rows.rows(), bg_rows);
    println!(
        "deepshap   {name:<7} rows {:>4} bg {:>6}: {secs:8.3} s  {:9.1} rows/s | forward rows x bg ({} passes) {base:7.3} s | ratio {:5.2} | efficiency gap {:.1e}",
        rows.rows(),
        bg_rows,
        rows.rows() as f64 / secs,
        rows.rows() * bg_rows,
        secs / base,
        phi.efficiency_gap()
    );
}

fn main() {
    let quick = std::env::var_os("CAUSARM_BENCH_QUICK").is_some();
    println!("causarm-explain bench: RAYON threads = {}", rayon::current_num_threads());
    let fm = forward_model(&[50], 1);
    let wide = forward_model(&[256, 256], 2);
    let rows = data(ROWS, 3);

    for bg in [1_000, 10_000] {
        deep_case("fm", &fm, &rows, bg);
    }
    for bg in [1_000, 10_000] {
        if quick && bg > 1_000 {
            continue;
        }
        deep_case("wide", &wide, &rows, bg);
    }

    // KernelSHAP: 100 background rows, shap's default budget 2 * 31 + 2048 coalitions.
    let background = data(100, 7);
    let opts = KernelOptions { n_samples: None, seed: 42 };
    let t = Instant::now();
    let kernel = KernelExplainer::new(&fm, &background).expect("explainer").explain(&rows, &opts).expect("explain");
    let secs = t.elapsed().as_secs_f64();
    let coalitions = 2 * INPUTS + 2048;
    let base = forward_passes(&fm, ROWS, coalitions * 100);
    println!(
        "kernelshap fm      rows {ROWS:>4} bg {:>6}: {secs:8.3} s  {:9.1} rows/s | forward rows x coalitions x bg ({} passes) {base:7.3} s | ratio {:5.2} | efficiency gap {:.1e}",
        100,
        ROWS as f64 / secs,
        ROWS * coalitions * 100,
        secs / base,
        kernel.efficiency_gap()
    );

    // Agreement of the two methods on the same model, rows and background.
    let deep = DeepExplainer::new(&fm, &background).expect("explainer").explain(&rows).expect("explain");
    let a = heat_map_agreement(&deep.mean_abs(), &kernel.mean_abs()).expect("same shape");
    println!(
        "agreement  fm DeepSHAP vs KernelSHAP (bg 100): heat-map Spearman {:.4}, Pearson {:.4}, max |cell diff| {:.2e} ({:.2}% of max cell); max |phi diff| {:.2e} (max |phi| {:.2e})",
        a.spearman,
        a.pearson,
        a.max_abs_diff,
        100.0 * a.max_rel_diff,
        deep.max_abs_diff(&kernel).expect("same shape"),
        deep.max_abs()
    );
}
