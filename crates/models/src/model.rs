//! What every trained model of this crate is: a [`Model`] holding the layout it was trained on,
//! its own spec (architecture, and for an inverse model which one), the training config and the
//! regressor (network plus normalisation). Accessors, checkpoints and exports are written once
//! here; [`crate::ForwardModel`] and [`crate::InverseModel`] are `Model`s of two specs and add only
//! what differs (how inputs and targets are assembled, prediction, evaluation).

use crate::checkpoint::{self, Header, ModelKind, NetworkHeader, NetworkKind};
use crate::config::TrainConfig;
use crate::error::{ModelError, Result};
use crate::export::DenseChainExport;
use crate::metrics::{Metrics, group_errors};
use crate::regressor::{DenseSpec, Regressor};
use burn::tensor::Device;
use causarm_dataset::{Matrix, NormStats, Transitions};
use causarm_layout::{Group, Layout};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Debug;
use std::path::Path;

mod sealed {
    pub trait Sealed {}
    impl Sealed for crate::FmConfig {}
    impl Sealed for crate::ImSpec {}
    impl Sealed for crate::PolicySpec {}
}

/// What distinguishes one model from another of the same kind, saved as the checkpoint's
/// `config`: [`crate::FmConfig`] for a forward model, [`crate::ImSpec`] for an inverse model.
pub trait ModelSpec: Clone + Debug + PartialEq + Serialize + DeserializeOwned + Send + Sync + sealed::Sealed {
    /// The kind its checkpoints say they hold.
    const KIND: ModelKind;
}

/// A trained (or loaded) model of spec `S`; see [`crate::ForwardModel`] and
/// [`crate::InverseModel`].
#[derive(Debug, Clone)]
pub struct Model<S> {
    pub(crate) spec: S,
    pub(crate) layout: Layout,
    pub(crate) train: Option<TrainConfig>,
    pub(crate) reg: Regressor,
}

impl<S: ModelSpec> Model<S> {
    /// The layout the model was trained on.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The model's spec (its architecture; for an inverse model also which one).
    pub fn spec(&self) -> &S {
        &self.spec
    }

    /// The training configuration, when known (it is saved in checkpoints).
    pub fn train_config(&self) -> Option<&TrainConfig> {
        self.train.as_ref()
    }

    /// The device the model computes on.
    pub fn device(&self) -> &Device {
        &self.reg.device
    }

    /// The input columns (a forward model: `[s(t), a(t)]`; an inverse model: `s(t)`, then the
    /// next-state columns it reads with the suffix `_next`).
    pub fn input_columns(&self) -> &[String] {
        &self.reg.meta.input_norm.columns
    }

    /// The output columns, in head order.
    pub fn output_columns(&self) -> &[String] {
        &self.reg.meta.target_norm.columns
    }

    /// The mean and standard deviation of the inputs (training set).
    pub fn input_normalisation(&self) -> &NormStats {
        &self.reg.meta.input_norm
    }

    /// The mean and standard deviation of the heads' targets (training set): of the outputs, or
    /// of their change where the model predicts one (e.g. `s(t+1) - s(t)` with
    /// [`crate::FmConfig::predict_delta`]).
    pub fn target_normalisation(&self) -> &NormStats {
        &self.reg.meta.target_norm
    }

    /// The model as a plain chain of dense layers (see [`DenseChainExport`]).
    pub fn export_dense_chain(&self) -> DenseChainExport {
        DenseChainExport::from_regressor(&self.reg)
    }

    /// Every weight and bias in module order (for determinism checks and debugging).
    pub fn flat_weights(&self) -> Vec<f32> {
        crate::net::flat_weights(&self.reg.net)
    }

    /// The checkpoint header: kind, layout, spec, training config, normalisation, network.
    fn header(&self) -> Header {
        Header {
            format: checkpoint::CHECKPOINT_FORMAT,
            kind: S::KIND,
            crate_version: env!("CARGO_PKG_VERSION").to_owned(),
            layout: self.layout.clone(),
            config: serde_json::to_value(&self.spec).expect("a model spec serialises"),
            train: self.train.clone(),
            regressor: self.reg.meta.clone(),
            network: NetworkHeader::new(NetworkKind::Dense, &self.reg.network),
        }
    }

    /// Writes a checkpoint (weights, spec, layout, normalisation) atomically to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::write(path.as_ref(), &self.header(), &self.reg.net)
    }

    /// Loads a checkpoint written by [`Model::save`] onto `device`, refusing one of another model
    /// kind ([`ModelError::WrongKind`]) or network kind ([`ModelError::WrongNetwork`]).
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let bad = |reason: String| ModelError::BadCheckpoint { path: path.to_owned(), reason };
        let (header, weights) = checkpoint::read(path, S::KIND, NetworkKind::Dense)?;
        let spec: S =
            serde_json::from_value(header.config).map_err(|e| bad(format!("{} config: {e}", S::KIND.name())))?;
        let network: DenseSpec = header.network.shape(path)?;
        let net = checkpoint::load_weights(path, network.shape(&header.regressor).zeros(device), weights)?;
        let reg = Regressor::from_parts(header.regressor, network, net, device.clone());
        Ok(Model { spec, layout: header.layout, train: header.train, reg })
    }

    /// [`Model::load`], refusing a checkpoint trained on another layout than `layout`
    /// ([`ModelError::LayoutMismatch`], naming both).
    pub fn load_for(path: impl AsRef<Path>, layout: &Layout, device: &Device) -> Result<Self> {
        let m = Self::load(path, device)?;
        check_layout(&m.layout, layout)?;
        Ok(m)
    }

    /// Writes the weights as SafeTensors with PyTorch's names and layout (`trunk.0.weight` of shape
    /// `[out, in]`, ...), plus the checkpoint header as JSON metadata; see the crate docs.
    pub fn export_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::export_safetensors(path.as_ref(), &self.header(), &self.reg.net)
    }

    /// Refuses data of another layout, or none.
    pub(crate) fn check_data(&self, data: &Transitions) -> Result<()> {
        check_layout(&self.layout, &data.layout)?;
        if data.is_empty() {
            return Err(ModelError::Empty("no transitions to evaluate".into()));
        }
        Ok(())
    }

    /// The errors of `pred` against `target` per output group (`groups` in output order).
    pub(crate) fn score(&self, groups: &[Group], pred: &Matrix, target: &Matrix) -> Metrics {
        group_errors(groups, pred.as_slice(), target.as_slice(), &self.reg.meta.target_norm.std)
    }
}

/// `"state [joints(8), effector_position(3)], action [joints(8)]"`: what a layout error shows.
pub(crate) fn summarise(layout: &Layout) -> String {
    let part = |gs: &[Group]| gs.iter().map(|g| format!("{}({})", g.name, g.len())).collect::<Vec<_>>().join(", ");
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
