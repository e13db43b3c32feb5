//! `cargo bench -p causarm-explain --bench explain`: DeepSHAP and KernelSHAP on MLPs shaped like
//! the thesis's experiment-2 forward model, each beside the plain forward passes of the same work.
//!
//! Set `CAUSARM_BENCH_QUICK=1` to skip the slow reference cases (the wide model with 10,000
//! background rows, KernelSHAP evaluated in `f64`).

use causarm_explain::{
    Activation, BatchModel, DeepExplainer, DenseChain, DenseLayer, KernelExplainer, KernelOptions, Matrix,
    exact_shapley, heat_map_agreement,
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

/// Trunk of tanh layers, then seven heads (tanh `HEAD_HIDDEN`, linear output) summing to 23 outputs.
fn forward_model(trunk: &[usize], seed: u64) -> DenseChain {
    forward_model_with_heads(trunk, HEAD_HIDDEN, seed)
}

/// [`forward_model`] with heads of `head_hidden` units.
fn forward_model_with_heads(trunk: &[usize], head_hidden: usize, seed: u64) -> DenseChain {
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
            vec![
                layer(&mut rng, width, head_hidden, Activation::Tanh),
                layer(&mut rng, head_hidden, k, Activation::Identity),
            ]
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
fn forward_passes(model: &dyn BatchModel, tasks: usize, rows_per_task: usize) -> f64 {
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

/// CPU seconds used by this process so far (Linux `/proc/self/stat`, USER_HZ = 100), so that runs
/// on a machine shared with other jobs can be judged: wall time can only be as low as CPU time / threads.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th of them.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (field(11) + field(12)) / 100.0
}

fn deep_case(name: &str, model: &DenseChain, rows: &Matrix, bg_rows: usize) {
    let background = data(bg_rows, 7);
    let (t, c) = (Instant::now(), cpu_seconds());
    let explainer = DeepExplainer::new(model, &background).expect("explainer");
    let phi = explainer.explain(rows).expect("explain");
    let (secs, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    let base = forward_passes(model, rows.rows(), bg_rows);
    println!(
        "deepshap   {name:<7} rows {:>4} bg {:>6}: {secs:8.3} s (cpu {cpu:7.2} s) {:9.1} rows/s | forward rows x bg ({} passes) {base:7.3} s | ratio {:5.2} | efficiency gap {:.1e}",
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
    println!(
        "causarm-explain bench: RAYON threads = {}, load average at start: {}",
        rayon::current_num_threads(),
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    let fm = forward_model(&[50], 1);
    let wide = forward_model(&[256, 256], 2);
    // The shape experiment 2 trains (FmConfig::experiment_2(): trunk 64-64, heads of 32; ~22k
    // parameters): `cargo bench -p causarm --bench explain_fm` times the trained one.
    let exp2 = forward_model_with_heads(&[64, 64], 32, 4);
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
    for bg in [1_000, 10_000] {
        if quick && bg > 1_000 {
            continue;
        }
        deep_case("exp2", &exp2, &rows, bg);
    }

    // KernelSHAP: 100 background rows, shap's default budget 2 * 31 + 2048 coalitions, the model
    // evaluated in f32 (as the trained model runs) and, for reference, in f64.
    let background = data(100, 7);
    let opts = KernelOptions { n_samples: None, seed: 42 };
    let coalitions = 2 * INPUTS + 2048;
    let fm32 = fm.to_f32();
    let mut kernels = Vec::new();
    for (label, model) in [("f32", &fm32 as &dyn BatchModel), ("f64", &fm as &dyn BatchModel)] {
        if quick && label == "f64" {
            continue;
        }
        let (t, c) = (Instant::now(), cpu_seconds());
        let kernel =
            KernelExplainer::new(model, &background).expect("explainer").explain(&rows, &opts).expect("explain");
        let (secs, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
        let base = forward_passes(model, ROWS, coalitions * 100);
        println!(
            "kernelshap fm {label} rows {ROWS:>4} bg {:>6}: {secs:8.3} s (cpu {cpu:7.2} s) {:9.1} rows/s | forward rows x coalitions x bg ({} passes) {base:7.3} s | ratio {:5.2} | efficiency gap {:.1e}",
            100,
            ROWS as f64 / secs,
            ROWS * coalitions * 100,
            secs / base,
            kernel.efficiency_gap()
        );
        kernels.push(kernel);
    }
    if let [k32, k64] = &kernels[..] {
        println!("kernelshap f32 vs f64 evaluation: max |phi diff| {:.2e}", k32.max_abs_diff(k64).expect("same shape"));
    }

    // Agreement of the two methods on the same model, rows and background.
    let kernel = &kernels[0];
    let deep = DeepExplainer::new(&fm, &background).expect("explainer").explain(&rows).expect("explain");
    let a = heat_map_agreement(&deep.mean_abs(), &kernel.mean_abs()).expect("same shape");
    println!(
        "agreement  fm DeepSHAP vs KernelSHAP (bg 100): heat-map Spearman {:.4}, Pearson {:.4}, max |cell diff| {:.2e} ({:.2}% of max cell); max |phi diff| {:.2e} (max |phi| {:.2e})",
        a.spearman,
        a.pearson,
        a.max_abs_diff,
        100.0 * a.max_rel_diff,
        deep.max_abs_diff(kernel).expect("same shape"),
        deep.max_abs()
    );

    // DeepSHAP against exact Shapley values on a small nonlinear forward model (10 inputs, heads).
    let small = {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let trunk = vec![layer(&mut rng, 10, 16, Activation::Tanh)];
        let heads = [2, 3, 1]
            .iter()
            .map(|&k| vec![layer(&mut rng, 16, 8, Activation::Tanh), layer(&mut rng, 8, k, Activation::Identity)])
            .collect();
        DenseChain::trunk_with_heads(trunk, heads).expect("chain")
    };
    let sdata = |n: usize, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Matrix::new(n, 10, (0..n * 10).map(|_| rng.random_range(-1.0..1.0)).collect()).expect("shape")
    };
    let (srows, sbg) = (sdata(100, 12), sdata(50, 13));
    let deep = DeepExplainer::new(&small, &sbg).expect("explainer").explain(&srows).expect("explain");
    let exact = exact_shapley(&small, &srows, &sbg).expect("exact");
    let a = heat_map_agreement(&deep.mean_abs(), &exact.mean_abs()).expect("same shape");
    println!(
        "closeness  small (10 in, 6 out) DeepSHAP vs exact: max |phi diff| {:.2e} = {:.1}% of max |phi|; heat-map Spearman {:.4}, max |cell diff| {:.1}% of max cell",
        deep.max_abs_diff(&exact).expect("same shape"),
        100.0 * deep.max_abs_diff(&exact).expect("same shape") / exact.max_abs(),
        a.spearman,
        100.0 * a.max_rel_diff
    );
}
