//! Value-vs-contribution statistics (the numbers behind Fig. 5.5's panels).

mod common;

use causarm_explain::{Activation, DeepExplainer, ExplainError};
use common::*;

#[test]
fn dependence_of_a_linear_model_is_the_sign_of_its_weight() {
    // A linear model: each input's contribution is w (x - mean b), perfectly correlated with x.
    let model = chain(4, &[3, 2], &[Activation::Identity]);
    let rows = data(5, 30, 3);
    let phi = DeepExplainer::new(&model, &data(6, 20, 3)).unwrap().explain(&rows).unwrap();
    for (i, j) in [(0, 0), (1, 1), (2, 0)] {
        let s = phi.dependence(&rows, i, j).unwrap();
        assert_eq!((s.input, s.output), (i, j));
        let w = model.layers()[0].weight(j, i);
        assert!((s.pearson - w.signum()).abs() < 1e-9 && (s.spearman - w.signum()).abs() < 1e-9, "{s:?}");
        assert!((s.mean_abs - phi.mean_abs().get(i, j)).abs() < 1e-12);
        // The panel's points: the input's values against its contributions, row by row.
        let (x, y) = (rows.column(i), phi.contributions(i, j).unwrap());
        assert_eq!((x.len(), y.len()), (30, 30));
    }
    let err = phi.dependence(&rows, 3, 0).unwrap_err();
    assert!(matches!(err, ExplainError::IndexOutOfRange { what: "input", index: 3, len: 3 }), "{err}");
    let err = phi.dependence(&data(7, 29, 3), 0, 0).unwrap_err();
    assert!(matches!(err, ExplainError::ShapeMismatch { .. }), "{err}");
}
