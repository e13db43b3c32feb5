//! KernelSHAP: exact when every coalition is enumerated, converging to exact Shapley values when
//! sampled, efficiency, seeding, determinism, agreement with DeepSHAP, and shape errors.

mod common;

use causarm_explain::{
    Activation, BatchModel, DeepExplainer, ExplainError, FnModel, KernelExplainer, KernelOptions, Matrix,
    exact_shapley, heat_map_agreement, synthetic_coalition_means,
};
use common::*;

use Activation::{Identity, Sigmoid, Tanh};

fn opts(n_samples: Option<usize>, seed: u64) -> KernelOptions {
    KernelOptions { n_samples, seed }
}

#[test]
fn exhaustive_enumeration_equals_exact_shapley_values() {
    let model = chain(1, &[7, 9, 3], &[Tanh, Sigmoid]);
    let bg = data(2, 12, 7);
    let rows = data(3, 4, 7);
    let kernel = KernelExplainer::new(&model, &bg).unwrap().explain(&rows, &opts(None, 0)).unwrap();
    let exact = exact_shapley(&model, &rows, &bg).unwrap();
    let diff = kernel.max_abs_diff(&exact).unwrap();
    assert!(diff < 1e-10, "diff {diff}");
    assert!(kernel.efficiency_gap() < 1e-12);
    assert!(exact.efficiency_gap() < 1e-12);
}

#[test]
fn sampled_estimates_converge_to_exact_shapley_values() {
    let model = chain(4, &[10, 8, 2], &[Tanh, Identity]);
    let bg = data(5, 4, 10);
    let rows = data(6, 2, 10);
    let exact = exact_shapley(&model, &rows, &bg).unwrap();
    let scale = exact.max_abs();
    let err = |n| {
        let k = KernelExplainer::new(&model, &bg).unwrap().explain(&rows, &opts(Some(n), 7)).unwrap();
        assert!(k.efficiency_gap() < 1e-12, "efficiency with {n} samples");
        k.max_abs_diff(&exact).unwrap() / scale
    };
    let (coarse, fine, full) = (err(60), err(600), err(1022));
    assert!(fine < coarse, "error did not shrink: {coarse} -> {fine}");
    assert!(fine < 0.05, "relative error with 600 of 1022 coalitions: {fine}");
    assert!(full < 1e-10, "all 1022 coalitions: {full}");
}

#[test]
fn seeded_and_independent_of_the_thread_count() {
    let model = chain(8, &[10, 6, 2], &[Tanh, Identity]);
    let bg = data(9, 5, 10);
    let rows = data(10, 5, 10);
    let run = |threads, seed| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| KernelExplainer::new(&model, &bg).unwrap().explain(&rows, &opts(Some(300), seed)).unwrap())
    };
    let a = run(1, 11);
    assert_eq!(a, run(3, 11));
    assert_eq!(a, run(2, 11));
    assert_ne!(a, run(2, 12));
}

#[test]
fn features_equal_to_the_whole_background_get_zero() {
    let model = chain(13, &[5, 4, 2], &[Tanh, Identity]);
    let mut bg = data(14, 8, 5).into_vec();
    let mut rows = data(15, 2, 5).into_vec();
    // Feature 2 is 0.5 everywhere, in the rows too; feature 4 only in the background.
    for r in 0..8 {
        bg[r * 5 + 2] = 0.5;
        bg[r * 5 + 4] = 0.25;
    }
    rows[2] = 0.5;
    rows[5 + 2] = 0.5;
    let (bg, rows) = (Matrix::new(8, 5, bg).unwrap(), Matrix::new(2, 5, rows).unwrap());
    let k = KernelExplainer::new(&model, &bg).unwrap().explain(&rows, &opts(None, 0)).unwrap();
    for r in 0..2 {
        assert_eq!(k.get(r, 2, 0), 0.0);
        assert_eq!(k.get(r, 2, 1), 0.0);
        assert!(k.get(r, 4, 0) != 0.0);
    }
    assert!(k.efficiency_gap() < 1e-12);
    // A single varying feature takes the whole difference.
    let one = Matrix::from_rows(&[[0.5, 0.5, 0.5, 0.5, 0.25]]).unwrap();
    let flat = Matrix::from_rows(&[[0.5, 0.5, 0.5, 0.5, 0.0]]).unwrap();
    let k = KernelExplainer::new(&model, &flat).unwrap().explain(&one, &opts(None, 0)).unwrap();
    let f = model.predict(one.row(0)).unwrap();
    let b = model.predict(flat.row(0)).unwrap();
    assert!((k.get(0, 4, 1) - (f[1] - b[1])).abs() < 1e-15);
}

#[test]
fn the_chains_coalition_shortcut_equals_synthetic_rows() {
    let model = heads_model(16, 9, 20, 5, &[3, 1]);
    let bg = data(17, 7, 9);
    let x = data(18, 1, 9).into_vec();
    let features = [0, 2, 3, 5, 8];
    let masks: Vec<bool> = (0..32u32).flat_map(|s| (0..5).map(move |k| s >> k & 1 == 1)).collect();
    let mut fast = vec![0.0; 32 * 4];
    let mut slow = vec![0.0; 32 * 4];
    model.coalition_means(&x, &bg, &features, &masks, &mut fast);
    synthetic_coalition_means(&model, &x, &bg, &features, &masks, &mut slow);
    assert!(max_abs_diff(&fast, &slow) < 1e-13, "{}", max_abs_diff(&fast, &slow));
    let f32_model = model.to_f32();
    f32_model.coalition_means(&x, &bg, &features, &masks, &mut fast);
    assert!(max_abs_diff(&fast, &slow) < 1e-5, "{}", max_abs_diff(&fast, &slow));
    // Any BatchModel works: a closure, through the synthetic rows.
    let f = FnModel::new(9, 4, |x: &[f64], y: &mut [f64]| model.predict_batch(x, 1, y));
    f.coalition_means(&x, &bg, &features, &masks, &mut fast);
    assert!(max_abs_diff(&fast, &slow) < 1e-15);
}

#[test]
fn kernel_and_deep_shap_agree_on_a_forward_model() {
    // A forward model with heads, 16 inputs (shap's default budget samples 2080 of 65534
    // coalitions); the benchmark runs the thesis's 31 inputs in release.
    let model = heads_model(19, 16, 16, 6, &[3, 3, 1]);
    let bg = data(20, 4, 16);
    let rows = data(21, 2, 16);
    let deep = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
    let kernel = KernelExplainer::new(&model.to_f32(), &bg).unwrap().explain(&rows, &opts(None, 3)).unwrap();
    assert!(kernel.efficiency_gap() < 1e-6);
    let a = heat_map_agreement(&deep.mean_abs(), &kernel.mean_abs()).unwrap();
    assert!(a.spearman > 0.9, "{a:?}");
    assert!(a.max_rel_diff < 0.3, "{a:?}");
}

#[test]
fn bad_shapes_give_clear_errors() {
    let model = chain(22, &[4, 2], &[Identity]);
    let err = KernelExplainer::new(&model, &data(1, 3, 5)).unwrap_err();
    assert!(matches!(err, ExplainError::FeatureCountMismatch { what: "background", expected: 4, got: 5 }));
    let err = KernelExplainer::new(&model, &Matrix::new(0, 4, vec![]).unwrap()).unwrap_err();
    assert!(matches!(err, ExplainError::EmptyBackground));
    let k = KernelExplainer::new(&model, &data(1, 3, 4)).unwrap();
    let err = k.explain(&data(2, 1, 3), &opts(None, 0)).unwrap_err();
    assert!(matches!(err, ExplainError::FeatureCountMismatch { what: "rows", expected: 4, got: 3 }));
    assert!(matches!(k.explain(&data(2, 1, 4), &opts(Some(0), 0)), Err(ExplainError::InvalidArgument(_))));
    let err = exact_shapley(&model, &data(2, 1, 4), &Matrix::new(0, 4, vec![]).unwrap()).unwrap_err();
    assert!(matches!(err, ExplainError::EmptyBackground));
}
