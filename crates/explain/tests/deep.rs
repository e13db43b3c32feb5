//! DeepSHAP: efficiency, exactness on linear models, closeness to exact Shapley values, agreement
//! with a naive implementation on many architectures, determinism, and shape errors.

mod common;

use causarm_explain::{
    Activation, DeepExplainer, DenseChain, DenseLayer, ExplainError, Matrix, exact_shapley, heat_map_agreement,
};
use common::*;

use Activation::{Identity, Relu, Sigmoid, Tanh};

#[test]
fn attributions_sum_to_output_minus_background_mean_for_every_output() {
    let model = chain(1, &[6, 9, 7, 4], &[Tanh, Relu, Sigmoid]);
    let rows = data(2, 5, 6);
    let bg = data(3, 40, 6);
    let phi = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
    assert!(phi.efficiency_gap() < 1e-5, "gap {}", phi.efficiency_gap());
    // Well inside the 1e-5 tolerance: the rescale rule telescopes exactly up to rounding.
    assert!(phi.efficiency_gap() < 1e-12, "gap {}", phi.efficiency_gap());
    // Base values are the background mean and predictions the model's outputs.
    let preds = model.predict_rows(&bg).unwrap();
    for j in 0..4 {
        let mean = preds.column(j).iter().sum::<f64>() / 40.0;
        assert!((phi.base_values()[j] - mean).abs() < 1e-12);
    }
    assert_eq!(phi.predictions()[..4], model.predict(rows.row(0)).unwrap()[..]);
}

#[test]
fn linear_models_give_exact_shapley_values() {
    let bg = data(4, 30, 5);
    let rows = data(5, 6, 5);
    for model in [chain(6, &[5, 3], &[Identity]), chain(7, &[5, 8, 3], &[Identity, Identity])] {
        let deep = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
        let exact = exact_shapley(&model, &rows, &bg).unwrap();
        assert!(deep.max_abs_diff(&exact).unwrap() < 1e-10, "diff {}", deep.max_abs_diff(&exact).unwrap());
    }
    // And the closed form W (x - mean b) for one layer.
    let model = chain(8, &[5, 2], &[Identity]);
    let deep = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
    let w = &model.layers()[0];
    for r in 0..rows.rows() {
        for i in 0..5 {
            let mean_b = bg.column(i).iter().sum::<f64>() / 30.0;
            for j in 0..2 {
                let want = w.weight(j, i) * (rows.get(r, i) - mean_b);
                assert!((deep.get(r, i, j) - want).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn small_nonlinear_model_is_close_to_exact_shapley_values() {
    let model = heads_model(9, 6, 10, 6, &[2, 1]);
    let bg = data(10, 30, 6);
    let rows = data(11, 20, 6);
    let deep = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
    let exact = exact_shapley(&model, &rows, &bg).unwrap();
    let rel = deep.max_abs_diff(&exact).unwrap() / exact.max_abs();
    let a = heat_map_agreement(&deep.mean_abs(), &exact.mean_abs()).unwrap();
    // DeepLIFT's rescale rule is not the Shapley value of a nonlinear model; on this one (measured:
    // 0.28 per attribution, heat-map rank correlation 0.98, 14% largest cell difference) it ranks
    // the input-output pairs almost alike.
    eprintln!("deep vs exact: max|diff|/max|exact| {rel:.4}, heat map {a:?}");
    assert!(rel < 0.4, "max |deep - exact| / max |exact| = {rel}");
    assert!(a.spearman > 0.95, "heat-map rank correlation {}", a.spearman);
    assert!(a.max_rel_diff < 0.25, "heat-map max rel diff {}", a.max_rel_diff);
}

#[test]
fn fast_deep_shap_equals_the_naive_backpropagation_on_many_shapes() {
    let bg = data(12, 37, 5); // 37: blocks of background rows do not divide it evenly
    let rows = data(13, 3, 5);
    // Scattered zeros in the last layer: supports that are not contiguous ranges.
    let mut scattered = chain(14, &[5, 6, 4], &[Tanh, Sigmoid]).layers().to_vec();
    let l = &scattered[1];
    let w: Vec<f64> = l.weights().iter().enumerate().map(|(k, &v)| if (k * 7) % 3 == 0 { 0.0 } else { v }).collect();
    scattered[1] = DenseLayer::new(6, 4, w, l.bias().to_vec(), Sigmoid).unwrap();
    let models = [
        chain(15, &[5, 3], &[Tanh]),
        chain(16, &[5, 7, 3], &[Relu, Identity]),
        chain(17, &[5, 8, 6, 4, 2], &[Tanh, Relu, Sigmoid, Identity]),
        chain(18, &[5, 6, 6, 3], &[Identity, Tanh, Sigmoid]),
        heads_model(19, 5, 8, 4, &[3, 1, 2]),
        DenseChain::new(scattered).unwrap(),
    ];
    for (k, model) in models.iter().enumerate() {
        let want = naive_deep_shap(model, &rows, &bg);
        for block in [1, 5, 64] {
            let got = DeepExplainer::new(model, &bg).unwrap().with_block_rows(block).explain(&rows).unwrap();
            let diff = max_abs_diff(got.as_slice(), &want);
            assert!(diff < 1e-12, "model {k}, block {block}: diff {diff}");
        }
    }
}

/// The shape of experiment 2's forward model, small: a two-layer trunk, heads of unequal output
/// counts (each explained down to the inputs on its own), one constant output, and a background
/// holding the explained rows themselves and near-copies of them (pre-activation differences of
/// zero, below and just above the rescale rule's threshold, where the Newton-step quotients must
/// agree with plain division).
#[test]
fn trunk_and_heads_explained_head_by_head_equal_the_naive_backpropagation() {
    let mut r = rng(30);
    let trunk = vec![layer(&mut r, 6, 9, Tanh), layer(&mut r, 9, 8, Tanh)];
    let mut heads: Vec<Vec<DenseLayer>> =
        [3, 1, 4, 2].iter().map(|&k| vec![layer(&mut r, 8, 5, Tanh), layer(&mut r, 5, k, Identity)]).collect();
    // Head 1's single output reads nothing: a constant, whose attributions are all zero.
    let h = &heads[1][1];
    heads[1][1] = DenseLayer::new(5, 1, vec![0.0; 5], h.bias().to_vec(), Identity).unwrap();
    let model = DenseChain::trunk_with_heads(trunk, heads).unwrap();
    assert_eq!(model.n_outputs(), 10);
    let rows = data(31, 4, 6);
    let mut bg = data(32, 45, 6).into_vec();
    for (k, scale) in [0.0, 1e-12, 1e-9, 3e-7, 1e-4].into_iter().enumerate() {
        for c in 0..6 {
            bg[k * 6 + c] = rows.get(k % 4, c) + scale * (c as f64 - 2.5);
        }
    }
    let bg = Matrix::new(45, 6, bg).unwrap();
    let want = naive_deep_shap(&model, &rows, &bg);
    for block in [None, Some(1), Some(7), Some(45), Some(512)] {
        let explainer = DeepExplainer::new(&model, &bg).unwrap();
        let explainer = match block {
            Some(b) => explainer.with_block_rows(b),
            None => explainer,
        };
        let got = explainer.explain(&rows).unwrap();
        let diff = max_abs_diff(got.as_slice(), &want);
        assert!(diff < 1e-12, "block {block:?}: diff {diff}");
        assert!(got.efficiency_gap() < 1e-12, "block {block:?}: gap {}", got.efficiency_gap());
        assert!((0..4).all(|r| (0..6).all(|i| got.get(r, i, 3) == 0.0)), "the constant output has attributions");
    }
}

#[test]
fn deeper_heads_and_heads_of_unequal_depth() {
    let mut r = rng(20);
    let trunk = vec![layer(&mut r, 4, 6, Tanh)];
    let heads = vec![
        vec![layer(&mut r, 6, 5, Tanh), layer(&mut r, 5, 4, Tanh), layer(&mut r, 4, 2, Identity)],
        vec![layer(&mut r, 6, 3, Tanh), layer(&mut r, 3, 1, Identity)],
    ];
    // A short head whose padding would fall under a tanh layer cannot be merged.
    let bad = DenseChain::trunk_with_heads(trunk.clone(), vec![heads[0].clone(), heads[1][..1].to_vec()]);
    assert!(matches!(bad, Err(ExplainError::InvalidArgument(_))));
    let mut padded = heads.clone();
    padded[1].insert(1, DenseLayer::identity(3).unwrap());
    let mut heads_lin = heads.clone();
    heads_lin[0][1] = layer(&mut r, 5, 4, Identity);
    let model = DenseChain::trunk_with_heads(trunk.clone(), heads_lin.clone()).unwrap();
    assert_eq!(model.n_outputs(), 3);
    // Predictions equal the heads evaluated separately.
    let x = [0.3, -0.7, 1.1, 0.2];
    let t = DenseChain::new(trunk.clone()).unwrap().predict(&x).unwrap();
    let h0 = DenseChain::new(heads_lin[0].clone()).unwrap().predict(&t).unwrap();
    let h1 = DenseChain::new(heads_lin[1].clone()).unwrap().predict(&t).unwrap();
    let y = model.predict(&x).unwrap();
    assert!(max_abs_diff(&y, &[h0[0], h0[1], h1[0]]) < 1e-14);
    let bg = data(21, 9, 4);
    let rows = data(22, 2, 4);
    let got = DeepExplainer::new(&model, &bg).unwrap().explain(&rows).unwrap();
    assert!(max_abs_diff(got.as_slice(), &naive_deep_shap(&model, &rows, &bg)) < 1e-12);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let model = heads_model(23, 8, 12, 5, &[3, 2]);
    let bg = data(24, 300, 8);
    let rows = data(25, 7, 8);
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| DeepExplainer::new(&model, &bg).unwrap().with_block_rows(32).explain(&rows).unwrap())
    };
    let one = run(1);
    for threads in [2, 3] {
        let other = run(threads);
        assert!(one.as_slice().iter().zip(other.as_slice()).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

#[test]
fn bad_shapes_give_clear_errors() {
    let model = chain(26, &[4, 3, 2], &[Tanh, Identity]);
    let err = DeepExplainer::new(&model, &data(1, 5, 3)).unwrap_err();
    assert!(matches!(err, ExplainError::FeatureCountMismatch { what: "background", expected: 4, got: 3 }));
    assert_eq!(err.to_string(), "background has 3 features per row, but the model takes 4");
    let empty = Matrix::new(0, 4, vec![]).unwrap();
    let err = DeepExplainer::new(&model, &empty).unwrap_err();
    assert!(matches!(err, ExplainError::EmptyBackground));
    assert!(err.to_string().contains("background sample is empty"));
    let explainer = DeepExplainer::new(&model, &data(1, 5, 4)).unwrap();
    let err = explainer.explain(&data(2, 3, 5)).unwrap_err();
    assert!(matches!(err, ExplainError::FeatureCountMismatch { what: "rows", expected: 4, got: 5 }));
    let mut nan = data(3, 2, 4).into_vec();
    nan[5] = f64::NAN;
    let err = explainer.explain(&Matrix::new(2, 4, nan).unwrap()).unwrap_err();
    assert!(matches!(err, ExplainError::NonFinite { index: 5, .. }), "{err}");

    // Layers that do not fit, weights of the wrong length, non-finite weights.
    let l1 = DenseLayer::new(4, 3, vec![0.1; 12], vec![0.0; 3], Tanh).unwrap();
    let l2 = DenseLayer::new(2, 1, vec![0.1; 2], vec![0.0], Identity).unwrap();
    let err = DenseChain::new(vec![l1, l2]).unwrap_err();
    assert!(matches!(err, ExplainError::LayerMismatch { layer: 1, inputs: 2, previous_outputs: 3 }));
    assert_eq!(err.to_string(), "layer 1 takes 2 inputs but the previous layer gives 3");
    let err = DenseLayer::new(4, 3, vec![0.1; 11], vec![0.0; 3], Tanh).unwrap_err();
    assert!(matches!(err, ExplainError::LengthMismatch { expected: 12, got: 11, .. }));
    let err = DenseLayer::new(2, 1, vec![0.1, f64::INFINITY], vec![0.0], Tanh).unwrap_err();
    assert!(matches!(err, ExplainError::NonFinite { index: 1, .. }));
    assert!(matches!(DenseChain::new(vec![]), Err(ExplainError::Empty(_))));
    assert!(matches!(model.predict(&[1.0, 2.0]), Err(ExplainError::FeatureCountMismatch { .. })));
}

#[test]
fn layer_helpers() {
    let a = DenseLayer::new(2, 1, vec![1.0, 2.0], vec![0.5], Tanh).unwrap();
    let b = DenseLayer::new(3, 2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], vec![0.1, 0.2], Tanh).unwrap();
    let bd = DenseLayer::block_diagonal(&[a.clone(), b.clone()]).unwrap();
    assert_eq!((bd.inputs(), bd.outputs()), (5, 3));
    assert_eq!(bd.weights(), &[1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 4.0, 5.0, 6.0]);
    assert_eq!(bd.bias(), &[0.5, 0.1, 0.2]);
    let c = DenseLayer::new(2, 2, vec![7.0, 8.0, 9.0, 10.0], vec![0.0, 1.0], Tanh).unwrap();
    let st = DenseLayer::stack(&[a.clone(), c]).unwrap();
    assert_eq!(st.weights(), &[1.0, 2.0, 7.0, 8.0, 9.0, 10.0]);
    assert!(DenseLayer::stack(&[a.clone(), b]).is_err());
    let im = DenseLayer::from_input_major(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], vec![0.0; 3], Identity).unwrap();
    assert_eq!(im.weights(), &[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    let f = DenseLayer::from_f32(2, 1, &[0.5f32, -0.25], &[1.0], Relu).unwrap();
    assert_eq!(f.weights(), &[0.5, -0.25]);
}
