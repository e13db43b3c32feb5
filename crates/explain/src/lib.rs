//! Explanations of causarm's forward model: which inputs at time `t` drive which outputs at
//! `t + 1` (thesis Sections 1.3, 4.3 and 5.2).
//!
//! The model is seen two ways: as a [`DenseChain`] of [`DenseLayer`]s (weights, bias, activation;
//! a trunk with heads becomes stacked and block-diagonal layers through
//! [`DenseChain::trunk_with_heads`]) for DeepSHAP, and as any [`BatchModel`] for KernelSHAP and
//! exact Shapley values. All three methods use the interventional form `v(S) = mean over the
//! background of f(x_S, b_{not S})` and give an [`Attributions`] tensor `[rows x inputs x outputs]`
//! whose entries, per row and output, sum to `f(x) - mean f(background)`.
//!
//! - [`DeepExplainer`]: DeepLIFT's rescale rule averaged over the background (shap's
//!   `DeepExplainer`), every output at once, as matrix products over blocks of background rows.
//!   Exact Shapley values for linear models.
//! - [`KernelExplainer`]: shap's `KernelExplainer` (Shapley kernel, complete coalition sizes while
//!   the budget allows, paired sampling for the rest, efficiency by elimination), seeded. Its cost
//!   is model evaluations, through [`BatchModel::coalition_means`]; the chains answer it without
//!   building synthetic rows, and [`DenseChain::to_f32`] evaluates the network in `f32` as the
//!   trained model does, about twice as fast.
//! - [`exact_shapley`]: enumeration of every coalition for up to [`MAX_EXACT_FEATURES`] features;
//!   the oracle of the tests.
//! - Aggregates: [`Attributions::mean_abs`] gives a [`HeatMap`] (Fig. 5.4),
//!   [`HeatMap::crop_inputs`] its action part (Fig. 5.2), [`Attributions::dependence`] the
//!   correlations of a value-vs-contribution panel (Fig. 5.5), [`heat_map_agreement`] compares
//!   two methods by rank correlation. Drawing them is `causarm-plot`'s work: this crate gives the
//!   numbers, names and points a figure is made of.
//!
//! Results are deterministic for given inputs and seed, whatever the number of rayon threads:
//! parallel work is collected and summed in index order. Model weights and all DeepSHAP and exact
//! arithmetic are `f64` (weights are row-major `outputs x inputs`, PyTorch's layout), so DeepSHAP's
//! attributions sum to the output difference to about 1e-15.
//!
//! ```
//! use causarm_explain::{
//!     Activation, DeepExplainer, DenseChain, DenseLayer, KernelExplainer, KernelOptions, Matrix,
//!     exact_shapley, heat_map_agreement,
//! };
//!
//! // A 3 -> 4 (tanh) -> 2 network.
//! let hidden = DenseLayer::new(3, 4, vec![
//!     0.5, -0.3, 0.8,
//!     -0.6, 0.2, 0.1,
//!     0.3, 0.9, -0.4,
//!     0.7, -0.5, 0.2,
//! ], vec![0.1, -0.2, 0.0, 0.3], Activation::Tanh)?;
//! let out = DenseLayer::new(4, 2, vec![1.0, -0.5, 0.3, 0.8, -0.2, 0.6, 0.9, -0.7], vec![0.0, 0.5], Activation::Identity)?;
//! let model = DenseChain::new(vec![hidden, out])?;
//!
//! let background = Matrix::from_rows(&[[0.0, 0.0, 0.0], [1.0, -1.0, 0.5], [-0.5, 0.5, 1.0]])?;
//! let rows = Matrix::from_rows(&[[0.8, 0.2, -0.6], [-1.0, 1.0, 0.3]])?;
//!
//! let deep = DeepExplainer::new(&model, &background)?.explain(&rows)?;
//! let kernel = KernelExplainer::new(&model, &background)?.explain(&rows, &KernelOptions::default())?;
//! let exact = exact_shapley(&model, &rows, &background)?;
//!
//! // Every row's attributions sum to f(x) - E[f(background)], for every output.
//! assert!(deep.efficiency_gap() < 1e-12 && kernel.efficiency_gap() < 1e-12);
//! // With 3 features KernelSHAP enumerates every coalition, so it is exact.
//! assert!(kernel.max_abs_diff(&exact)? < 1e-10);
//! // DeepSHAP approximates the Shapley values of a nonlinear model.
//! let agreement = heat_map_agreement(&deep.mean_abs(), &exact.mean_abs())?;
//! assert!(agreement.max_rel_diff < 0.5);
//! # Ok::<(), causarm_explain::ExplainError>(())
//! ```
#![deny(missing_docs)]

mod attributions;
mod deep;
mod error;
mod exact;
mod kernel;
mod matrix;
mod model;
mod net;
mod simd;
mod stats;

pub use attributions::{Agreement, Attributions, DependenceStats, FeatureNames, HeatMap, heat_map_agreement};
pub use deep::DeepExplainer;
pub use error::{ExplainError, Result};
pub use exact::{MAX_EXACT_FEATURES, exact_shapley};
pub use kernel::{KernelExplainer, KernelOptions};
pub use matrix::Matrix;
pub use model::{
    Activation, BatchModel, DenseChain, DenseChainF32, DenseLayer, FnModel, RESCALE_EPS, synthetic_coalition_means,
};
pub use stats::{pearson, ranks, spearman};
