//! The forward model `FM: [s(t), a(t)] -> s(t+1)` (Eq. 4.1): a shared trunk and one head per state
//! group, trained on Eq. 4.2.

use crate::checkpoint::ModelKind;
use crate::config::{FmConfig, TrainConfig};
use crate::error::{ModelError, Result};
use crate::metrics::Metrics;
use crate::model::{Model, ModelSpec, check_matrix, hcat};
use crate::regressor::{DenseSpec, Regressor, RegressorSpec};
use crate::tm::FrozenRegressor;
use crate::trainer::TrainReport;
use burn::tensor::Device;
use causarm_dataset::{Matrix, Transitions};
use causarm_layout::{FeatureKind, Layout, groups, wrap_angle};

/// A trained forward model: predicts `s(t+1)` from `s(t)` and `a(t)`, in physical units.
///
/// Inputs are `[s(t), a(t)]` standardised with the training set's mean and standard deviation.
/// With [`FmConfig::predict_delta`] (the default) each head predicts the standardised change
/// `s(t+1) - s(t)` of its group (angles: the wrapped change) and the model adds `s(t)` back;
/// otherwise it predicts the standardised `s(t+1)`. Predicted angles are wrapped to [-pi, pi].
/// Accessors, checkpoints and exports are those of every [`Model`].
///
/// Training clips the change of each cube-orientation column (the object rotation groups; not the
/// effector's rotation, which the joints determine, nor the joints) to
/// the 95th percentile of its magnitude over the training rows (winsorising: the heads' MSE then
/// bounds the pull of those rows). A released cube tumbles: a few transitions turn it by a large
/// angle in one step, which `s(t)` (no velocities) cannot predict. Unclipped, those rows dominate
/// the object-rotation head's MSE and its standardisation, and the head can lose to predicting no
/// change.
/// Only the training targets change: prediction, the dense-chain export and the checkpoint are
/// those of an unclipped model.
pub type ForwardModel = Model<FmConfig>;

/// The quantile of a rotation column's |change| above which training clips it (see
/// [`ForwardModel`]; keep its docs in step): chosen on experiment 2's data, where lower quantiles
/// still helped the cubes' rotation but began to cost the effector's.
pub(crate) const ROTATION_CLIP_QUANTILE: f64 = 0.95;

/// The rotation groups of free bodies (the cubes), whose changes training clips. The effector's
/// rotation is a function of the joints and their change, so nothing about it is unpredictable
/// and it is never clipped (clipping it costs the effector-rotation head accuracy).
const OBJECT_ROTATIONS: [&str; 3] = [groups::OBJECT_ROTATION, groups::OBJECT1_ROTATION, groups::OBJECT2_ROTATION];

impl ModelSpec for FmConfig {
    const KIND: ModelKind = ModelKind::ForwardModel;
}

impl Model<FmConfig> {
    /// Trains a forward model on `data` (all of it: select a fold's rows first). `progress` is
    /// called after each epoch with the epoch (0-based) and its mean loss.
    pub fn train(
        data: &Transitions,
        config: &FmConfig,
        train: &TrainConfig,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(ForwardModel, TrainReport)> {
        config.validate()?;
        let layout = data.layout.clone();
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        let x = hcat(data.states.as_slice(), sd, data.actions.as_slice(), ad);
        let spec = Self::regressor_spec(&layout, config);
        let next = clip_rotation_changes(data);
        let (reg, report) = Regressor::fit(spec, &x, &next, train, device, progress)?;
        Ok((Model { spec: config.clone(), layout, train: Some(train.clone()), reg }, report))
    }

    fn regressor_spec(layout: &Layout, config: &FmConfig) -> RegressorSpec {
        let sd = layout.state_dim();
        let mut inputs: Vec<String> = layout.state_columns().into_iter().map(str::to_owned).collect();
        inputs.extend(layout.action_columns().into_iter().map(str::to_owned));
        RegressorSpec {
            input_columns: inputs,
            output_columns: layout.state_columns().into_iter().map(|c| format!("{c}_next")).collect(),
            head_sizes: layout.state.iter().map(|g| g.len()).collect(),
            skip: (0..sd).map(|i| config.predict_delta.then_some(i)).collect(),
            periodic: layout.state_kinds().into_iter().map(|k| k.is_periodic()).collect(),
            network: DenseSpec {
                trunk: config.trunk.clone(),
                head_hidden: config.head.clone(),
                activation: config.activation,
                linear_skip: config.linear_skip,
            },
            std_floor: config.std_floor,
        }
    }

    /// The architecture.
    pub fn config(&self) -> &FmConfig {
        &self.spec
    }

    /// Predicts `s(t+1)` for rows of `s(t)` (`n x state_dim`) and `a(t)` (`n x action_dim`).
    pub fn predict(&self, states: &Matrix, actions: &Matrix) -> Result<Matrix> {
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        check_matrix("states", states, sd)?;
        check_matrix("actions", actions, ad)?;
        if states.rows() != actions.rows() {
            return Err(ModelError::Shape { what: "action rows".into(), expected: states.rows(), got: actions.rows() });
        }
        let y = self.predict_rows(states.as_slice(), actions.as_slice())?;
        Ok(Matrix::new(states.rows(), sd, y)?)
    }

    /// [`ForwardModel::predict`] on plain row-major slices.
    pub fn predict_rows(&self, states: &[f32], actions: &[f32]) -> Result<Vec<f32>> {
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        let n = states.len() / sd;
        if states.len() != n * sd || actions.len() != n * ad {
            return Err(ModelError::Shape { what: "actions (values)".into(), expected: n * ad, got: actions.len() });
        }
        Ok(self.reg.predict(&hcat(states, sd, actions, ad)))
    }

    /// The model as a differentiable function of `[batch, state]` and `[batch, action]` tensors on
    /// `device` (its weights frozen): `s(t+1)` in physical units, as [`ForwardModel::predict`]
    /// computes it (for L_TM^(II)).
    pub(crate) fn frozen(&self, device: &Device) -> FrozenRegressor {
        FrozenRegressor::new(&self.reg, None, device)
    }

    /// Predicts on `data` and returns the errors per head against `data.next_states`.
    pub fn evaluate(&self, data: &Transitions) -> Result<Metrics> {
        self.check_data(data)?;
        let pred = self.predict(&data.states, &data.actions)?;
        Ok(self.score(&self.layout.state, &pred, &data.next_states))
    }
}

/// `data.next_states` with each orientation column's change `wrap(s(t+1) - s(t))` clipped to the
/// [`ROTATION_CLIP_QUANTILE`] quantile of its magnitude over `data` (row-major, `n x state_dim`).
fn clip_rotation_changes(data: &Transitions) -> Vec<f32> {
    let (n, sd) = (data.len(), data.layout.state_dim());
    let (states, mut next) = (data.states.as_slice(), data.next_states.as_slice().to_vec());
    let change =
        |next: &[f32], r: usize, c: usize| wrap_angle(f64::from(next[r * sd + c]) - f64::from(states[r * sd + c]));
    let clipped = data.layout.state.iter().flat_map(|g| {
        let free_body = g.kind == FeatureKind::Angle && OBJECT_ROTATIONS.contains(&g.name.as_str());
        std::iter::repeat_n(free_body, g.len())
    });
    for (c, clip) in clipped.enumerate() {
        if !clip || n == 0 {
            continue;
        }
        let mut sizes: Vec<f64> = (0..n).map(|r| change(&next, r, c).abs()).collect();
        let k = ((n - 1) as f64 * ROTATION_CLIP_QUANTILE) as usize;
        let limit = *sizes.select_nth_unstable_by(k, f64::total_cmp).1;
        for r in 0..n {
            let d = change(&next, r, c);
            if d.abs() > limit {
                next[r * sd + c] = wrap_angle(f64::from(states[r * sd + c]) + limit.copysign(d)) as f32;
            }
        }
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_cube_rotation_changes_beyond_the_quantile_are_clipped_and_wrapped() {
        let layout = Layout::experiment_2();
        let (sd, ad, n) = (layout.state_dim(), layout.action_dim(), 100);
        let rot = layout.state_range(causarm_layout::groups::OBJECT_ROTATION).unwrap();
        let joint = layout.state_range(causarm_layout::groups::JOINTS).unwrap().start;
        let effector = layout.state_range(causarm_layout::groups::EFFECTOR_ROTATION).unwrap().start;
        let (c, a) = (rot.start, rot.start + 1);
        let mut states = vec![0.0f32; n * sd];
        let mut next = vec![0.0f32; n * sd];
        for r in 0..n {
            // Column c: changes 0.01 r (the largest five, 0.95..0.99, are beyond the quantile),
            // starting near +pi so that the changes cross it; column a: no change at all.
            states[r * sd + c] = 3.1;
            next[r * sd + c] = wrap_angle(3.1 + 0.01 * r as f64) as f32;
            states[r * sd + joint] = 0.0;
            next[r * sd + joint] = 0.1 * r as f32;
            next[r * sd + effector] = 0.01 * r as f32;
        }
        let m = |v: Vec<f32>, cols: usize| Matrix::new(n, cols, v).unwrap();
        let data = Transitions {
            layout: layout.clone(),
            states: m(states.clone(), sd),
            actions: m(vec![0.0; n * ad], ad),
            next_states: m(next.clone(), sd),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
        };
        let clipped = clip_rotation_changes(&data);
        let limit = 0.01 * ((n - 1) as f64 * ROTATION_CLIP_QUANTILE).floor();
        for r in 0..n {
            let d = wrap_angle(f64::from(clipped[r * sd + c]) - 3.1);
            let want = (0.01 * r as f64).min(limit);
            assert!((d - want).abs() < 1e-5, "row {r}: change {d}, want {want}");
            assert!(clipped[r * sd + c].abs() <= std::f32::consts::PI, "row {r} not wrapped");
            assert_eq!(clipped[r * sd + a], next[r * sd + a]);
            assert_eq!(clipped[r * sd + joint], next[r * sd + joint], "a joint was clipped");
            assert_eq!(clipped[r * sd + effector], next[r * sd + effector], "the effector's rotation was clipped");
        }
    }
}
