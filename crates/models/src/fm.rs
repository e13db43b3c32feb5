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
use causarm_layout::Layout;

/// A trained forward model: predicts `s(t+1)` from `s(t)` and `a(t)`, in physical units.
///
/// Inputs are `[s(t), a(t)]` standardised with the training set's mean and standard deviation.
/// With [`FmConfig::predict_delta`] (the default) each head predicts the standardised change
/// `s(t+1) - s(t)` of its group (angles: the wrapped change) and the model adds `s(t)` back;
/// otherwise it predicts the standardised `s(t+1)`. Predicted angles are wrapped to [-pi, pi].
/// Accessors, checkpoints and exports are those of every [`Model`].
pub type ForwardModel = Model<FmConfig>;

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
        let (reg, report) = Regressor::fit(spec, &x, data.next_states.as_slice(), train, device, progress)?;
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
