//! The forward model `FM: [s(t), a(t)] -> s(t+1)` (Eq. 4.1): a shared trunk and one head per state
//! group, trained on Eq. 4.2.

use crate::checkpoint::{self, Header, ModelKind};
use crate::config::{FmConfig, TrainConfig};
use crate::error::{ModelError, Result};
use crate::export::DenseChainExport;
use crate::metrics::{Metrics, group_errors};
use crate::regressor::{Regressor, RegressorSpec, TrainReport};
use burn::tensor::Device;
use causarm_dataset::{Matrix, Transitions};
use causarm_layout::Layout;
use std::path::Path;

/// A trained forward model: predicts `s(t+1)` from `s(t)` and `a(t)`, in physical units.
///
/// Inputs are `[s(t), a(t)]` standardised with the training set's mean and standard deviation.
/// With [`FmConfig::predict_delta`] (the default) each head predicts the standardised change
/// `s(t+1) - s(t)` of its group (angles: the wrapped change) and the model adds `s(t)` back;
/// otherwise it predicts the standardised `s(t+1)`. Predicted angles are wrapped to [-pi, pi].
#[derive(Debug, Clone)]
pub struct ForwardModel {
    pub(crate) config: FmConfig,
    pub(crate) layout: Layout,
    pub(crate) train: Option<TrainConfig>,
    pub(crate) reg: Regressor,
}

/// `"state [joints(8), effector_position(3)], action [joints(8)]"`: what a layout error shows.
pub(crate) fn summarise(layout: &Layout) -> String {
    let part = |gs: &[causarm_layout::Group]| {
        gs.iter().map(|g| format!("{}({})", g.name, g.len())).collect::<Vec<_>>().join(", ")
    };
    format!("state [{}], action [{}]", part(&layout.state), part(&layout.action))
}

pub(crate) fn check_layout(expected: &Layout, found: &Layout) -> Result<()> {
    // Commands are not model inputs: a layout differing only there is the same to a model.
    if expected.state != found.state || expected.action != found.action {
        return Err(ModelError::LayoutMismatch { expected: summarise(expected), found: summarise(found) });
    }
    Ok(())
}

pub(crate) fn check_matrix(what: &str, m: &Matrix, cols: usize) -> Result<()> {
    if m.cols() != cols {
        return Err(ModelError::Shape { what: format!("{what} columns"), expected: cols, got: m.cols() });
    }
    Ok(())
}

/// Interleaves two row-major matrices of equal row count: `[a_r, b_r]` for each row `r`.
pub(crate) fn hcat(a: &[f32], da: usize, b: &[f32], db: usize) -> Vec<f32> {
    let n = a.len().checked_div(da).unwrap_or_else(|| b.len() / db.max(1));
    let mut out = Vec::with_capacity(n * (da + db));
    for r in 0..n {
        out.extend_from_slice(&a[r * da..(r + 1) * da]);
        out.extend_from_slice(&b[r * db..(r + 1) * db]);
    }
    out
}

impl ForwardModel {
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
        let spec = Self::spec(&layout, config);
        let (reg, report) = Regressor::fit(spec, &x, data.next_states.as_slice(), train, device, progress)?;
        Ok((ForwardModel { config: config.clone(), layout, train: Some(train.clone()), reg }, report))
    }

    fn spec(layout: &Layout, config: &FmConfig) -> RegressorSpec {
        let sd = layout.state_dim();
        let mut inputs: Vec<String> = layout.state_columns().into_iter().map(str::to_owned).collect();
        inputs.extend(layout.action_columns().into_iter().map(str::to_owned));
        RegressorSpec {
            input_columns: inputs,
            output_columns: layout.state_columns().into_iter().map(|c| format!("{c}_next")).collect(),
            head_sizes: layout.state.iter().map(|g| g.len()).collect(),
            skip: (0..sd).map(|i| config.predict_delta.then_some(i)).collect(),
            periodic: layout.state_kinds().into_iter().map(|k| k.is_periodic()).collect(),
            trunk: config.trunk.clone(),
            head_hidden: config.head.clone(),
            activation: config.activation,
            linear_skip: config.linear_skip,
            std_floor: config.std_floor,
        }
    }

    /// The layout the model was trained on (its heads are the state groups).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The architecture.
    pub fn config(&self) -> &FmConfig {
        &self.config
    }

    /// The training configuration, when known (it is saved in checkpoints).
    pub fn train_config(&self) -> Option<&TrainConfig> {
        self.train.as_ref()
    }

    /// The device the model computes on.
    pub fn device(&self) -> &Device {
        &self.reg.device
    }

    /// The input columns, `[s(t), a(t)]`.
    pub fn input_columns(&self) -> &[String] {
        &self.reg.meta.input_norm.columns
    }

    /// The mean and standard deviation of the inputs `[s(t), a(t)]` (training set).
    pub fn input_normalisation(&self) -> &causarm_dataset::NormStats {
        &self.reg.meta.input_norm
    }

    /// The mean and standard deviation of the heads' targets (training set): of `s(t+1) - s(t)`
    /// with [`FmConfig::predict_delta`], else of `s(t+1)`.
    pub fn target_normalisation(&self) -> &causarm_dataset::NormStats {
        &self.reg.meta.target_norm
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

    /// Predicts on `data` and returns the errors per head against `data.next_states`.
    pub fn evaluate(&self, data: &Transitions) -> Result<Metrics> {
        check_layout(&self.layout, &data.layout)?;
        if data.is_empty() {
            return Err(ModelError::Empty("no transitions to evaluate".into()));
        }
        let pred = self.predict(&data.states, &data.actions)?;
        Ok(group_errors(
            &self.layout.state,
            pred.as_slice(),
            data.next_states.as_slice(),
            &self.reg.meta.target_norm.std,
        ))
    }

    /// The model as a plain chain of dense layers (see [`DenseChainExport`]).
    pub fn export_dense_chain(&self) -> DenseChainExport {
        DenseChainExport::from_regressor(&self.reg)
    }

    /// The checkpoint header: kind, layout, config, training config, normalisation, shape.
    fn header(&self) -> Header {
        let config = serde_json::to_value(&self.config).expect("serialisable");
        Header::new(ModelKind::ForwardModel, &self.layout, config, self.train.clone(), &self.reg)
    }

    /// Writes a checkpoint (weights, config, layout, normalisation) atomically to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::write(path.as_ref(), &self.header(), &self.reg)
    }

    /// Loads a checkpoint written by [`ForwardModel::save`] onto `device`.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<ForwardModel> {
        let path = path.as_ref();
        let (header, reg) = checkpoint::read(path, ModelKind::ForwardModel, device)?;
        let config = serde_json::from_value(header.config.clone())
            .map_err(|e| ModelError::BadCheckpoint { path: path.to_owned(), reason: format!("FM config: {e}") })?;
        Ok(ForwardModel { config, layout: header.layout, train: header.train, reg })
    }

    /// [`ForwardModel::load`], refusing a checkpoint trained on another layout than `layout`.
    pub fn load_for(path: impl AsRef<Path>, layout: &Layout, device: &Device) -> Result<ForwardModel> {
        let m = Self::load(path, device)?;
        check_layout(&m.layout, layout)?;
        Ok(m)
    }

    /// Writes the weights as SafeTensors with PyTorch's names and layout (`trunk.0.weight` of shape
    /// `[out, in]`, ...), plus the config and normalisation as JSON metadata; see the crate docs.
    pub fn export_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::export_safetensors(path.as_ref(), &self.header(), &self.reg)
    }

    /// Every weight and bias in module order (for determinism checks and debugging).
    pub fn flat_weights(&self) -> Vec<f32> {
        crate::net::flat_weights(&self.reg.net)
    }
}
