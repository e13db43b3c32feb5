//! Exact Shapley values against hand-computed ones.

mod common;

use causarm_explain::{ExplainError, FnModel, MAX_EXACT_FEATURES, Matrix, exact_shapley};

#[test]
fn interaction_is_split_evenly_and_linear_terms_kept() {
    // f = x0 x1 + 2 x2 against the single baseline 0: phi0 = phi1 = x0 x1 / 2, phi2 = 2 x2.
    let f = FnModel::new(3, 1, |x: &[f64], y: &mut [f64]| y[0] = x[0] * x[1] + 2.0 * x[2]);
    let bg = Matrix::from_rows(&[[0.0, 0.0, 0.0]]).unwrap();
    let rows = Matrix::from_rows(&[[2.0, 3.0, -1.0], [0.5, -4.0, 0.25]]).unwrap();
    let phi = exact_shapley(&f, &rows, &bg).unwrap();
    for r in 0..2 {
        let x = rows.row(r);
        assert!((phi.get(r, 0, 0) - x[0] * x[1] / 2.0).abs() < 1e-14);
        assert!((phi.get(r, 1, 0) - x[0] * x[1] / 2.0).abs() < 1e-14);
        assert!((phi.get(r, 2, 0) - 2.0 * x[2]).abs() < 1e-14);
    }
    assert_eq!(phi.base_values(), &[0.0]);
}

#[test]
fn max_of_three_against_two_baselines() {
    // f = max(x0, x1, x2); background rows b1 = 0, b2 = (1, 0, 0); x = (1, 2, 3).
    // Interventional values averaged over both baselines, computed by hand:
    // baseline 0: phi = (1/3, 5/6, 11/6); baseline (1,0,0): x0 equals b0, so phi = (0, 1/2, 3/2).
    let f = FnModel::new(3, 1, |x: &[f64], y: &mut [f64]| y[0] = x[0].max(x[1]).max(x[2]));
    let bg = Matrix::from_rows(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]).unwrap();
    let rows = Matrix::from_rows(&[[1.0, 2.0, 3.0]]).unwrap();
    let phi = exact_shapley(&f, &rows, &bg).unwrap();
    let want = [(1.0 / 3.0) / 2.0, (5.0 / 6.0 + 0.5) / 2.0, (11.0 / 6.0 + 1.5) / 2.0];
    for (i, w) in want.iter().enumerate() {
        assert!((phi.get(0, i, 0) - w).abs() < 1e-14, "feature {i}: {} vs {w}", phi.get(0, i, 0));
    }
    assert!(phi.efficiency_gap() < 1e-14);
}

#[test]
fn too_many_varying_features_is_an_error() {
    let n = MAX_EXACT_FEATURES + 1;
    let f = FnModel::new(n, 1, |x: &[f64], y: &mut [f64]| y[0] = x.iter().sum());
    let bg = Matrix::zeros(1, n);
    let rows = Matrix::new(1, n, vec![1.0; n]).unwrap();
    let err = exact_shapley(&f, &rows, &bg).unwrap_err();
    assert!(matches!(err, ExplainError::TooManyFeatures { features: 21, max: 20 }), "{err}");
    // Features equal to the background do not count: 21 features, 3 of them varying.
    let mut x = vec![0.0; n];
    x[1] = 1.0;
    x[5] = 2.0;
    x[20] = -1.0;
    let ok = exact_shapley(&f, &Matrix::new(1, n, x).unwrap(), &bg).unwrap();
    assert_eq!(ok.get(0, 0, 0), 0.0);
    assert!((ok.get(0, 1, 0) - 1.0).abs() < 1e-15);
    assert!((ok.get(0, 5, 0) - 2.0).abs() < 1e-15);
    assert!((ok.get(0, 20, 0) + 1.0).abs() < 1e-15);
}
