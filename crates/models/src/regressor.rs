//! The engine under the forward and inverse models: a dense [`Net`] with its input and target
//! normalisation and an optional identity skip from inputs to outputs (the residual
//! `s(t+1) = s(t) + delta`), trained by the core in [`crate::trainer`].
//!
//! Loss (Eq. 4.2): the mean over heads of each head's MSE on the normalised targets.

use crate::config::{Activation, TrainConfig};
use crate::error::{ModelError, Result};
use crate::net::{Net, NetShape};
use crate::trainer::{
    HeadBatch, HeadData, Objective, Samples, Standardiser, TrainReport, Trainer, mean_head_mse, norm_stats,
};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::NormStats;
use causarm_layout::wrap_angle;
use serde::{Deserialize, Serialize};

/// Rows per forward pass when predicting (bounds memory on large inputs).
const PREDICT_CHUNK: usize = 16_384;

/// What a regressor reads and writes, whatever its network: the normalisation, the heads, the
/// identity skip and which outputs are angles (the checkpoint header's `regressor`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RegressorMeta {
    /// Input normalisation; its `columns` name the inputs.
    pub(crate) input_norm: NormStats,
    /// Normalisation of the network's targets (outputs minus skip); its `columns` name the outputs.
    pub(crate) target_norm: NormStats,
    /// Outputs per head, in order.
    pub(crate) head_sizes: Vec<usize>,
    /// For each output, the input added to the network's denormalised output (identity skip).
    pub(crate) skip: Vec<Option<usize>>,
    /// For each output, whether it is an angle (differences wrapped, predictions wrapped).
    pub(crate) periodic: Vec<bool>,
}

impl RegressorMeta {
    pub(crate) fn inputs(&self) -> usize {
        self.input_norm.columns.len()
    }

    pub(crate) fn outputs(&self) -> usize {
        self.target_norm.columns.len()
    }
}

/// The dense network's hyperparameters (the checkpoint header's `network` of kind `dense`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DenseSpec {
    /// Hidden widths of the trunk and of each head.
    pub(crate) trunk: Vec<usize>,
    pub(crate) head_hidden: Vec<usize>,
    pub(crate) activation: Activation,
    /// Whether each head has a linear bypass from the (normalised) inputs.
    pub(crate) linear_skip: bool,
}

impl DenseSpec {
    pub(crate) fn shape(&self, meta: &RegressorMeta) -> NetShape {
        NetShape {
            inputs: meta.inputs(),
            trunk: self.trunk.clone(),
            head_hidden: self.head_hidden.clone(),
            head_outputs: meta.head_sizes.clone(),
            activation: self.activation,
            linear_skip: self.linear_skip,
        }
    }
}

/// What a regressor is to learn, before the data are seen.
#[derive(Debug, Clone)]
pub(crate) struct RegressorSpec {
    pub(crate) input_columns: Vec<String>,
    pub(crate) output_columns: Vec<String>,
    pub(crate) head_sizes: Vec<usize>,
    pub(crate) skip: Vec<Option<usize>>,
    pub(crate) periodic: Vec<bool>,
    pub(crate) network: DenseSpec,
    pub(crate) std_floor: f64,
}

/// A trained (or loaded) network with its normalisation, on a plain (non-autodiff) device.
#[derive(Debug, Clone)]
pub(crate) struct Regressor {
    pub(crate) meta: RegressorMeta,
    pub(crate) network: DenseSpec,
    pub(crate) net: Net,
    pub(crate) device: Device,
    input: Standardiser,
    target: Standardiser,
}

impl Objective for Net {
    type Batch = HeadBatch<2>;

    fn loss(&self, batch: HeadBatch<2>) -> Tensor<1> {
        mean_head_mse(self.forward_heads(batch.inputs), batch.targets)
    }
}

impl Regressor {
    pub(crate) fn from_parts(meta: RegressorMeta, network: DenseSpec, net: Net, device: Device) -> Self {
        Regressor {
            input: Standardiser::new(&meta.input_norm),
            target: Standardiser::new(&meta.target_norm),
            meta,
            network,
            net,
            device,
        }
    }

    /// The network's targets: `y - x[skip]` (wrapped for angles), row-major.
    fn targets(meta_skip: &[Option<usize>], periodic: &[bool], x: &[f32], y: &[f32], din: usize) -> Vec<f32> {
        let dout = meta_skip.len();
        let mut t = Vec::with_capacity(y.len());
        for (xr, yr) in x.chunks_exact(din).zip(y.chunks_exact(dout)) {
            for j in 0..dout {
                let base = meta_skip[j].map_or(0.0, |i| xr[i]);
                let d = yr[j] - base;
                t.push(if periodic[j] { wrap_angle(d as f64) as f32 } else { d });
            }
        }
        t
    }

    /// Trains a new regressor on raw inputs `x` (`n x inputs`) and raw outputs `y` (`n x outputs`).
    pub(crate) fn fit(
        spec: RegressorSpec,
        x: &[f32],
        y: &[f32],
        train: &TrainConfig,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(Regressor, TrainReport)> {
        let mut trainer = Trainer::new(train, device, progress)?;
        let (din, dout) = (spec.input_columns.len(), spec.output_columns.len());
        debug_assert_eq!(spec.skip.len(), dout);
        debug_assert_eq!(spec.head_sizes.iter().sum::<usize>(), dout);
        let n = x.len() / din.max(1);
        if n == 0 {
            return Err(ModelError::Empty("no training transitions".into()));
        }
        if y.len() != n * dout {
            return Err(ModelError::Shape { what: "training targets".into(), expected: n * dout, got: y.len() });
        }
        let t = Self::targets(&spec.skip, &spec.periodic, x, y, din);
        let meta = RegressorMeta {
            input_norm: norm_stats(x, &spec.input_columns, spec.std_floor),
            target_norm: norm_stats(&t, &spec.output_columns, spec.std_floor),
            head_sizes: spec.head_sizes,
            skip: spec.skip,
            periodic: spec.periodic,
        };
        let data = HeadData::<2> {
            inputs: Samples::rows(Standardiser::new(&meta.input_norm).apply(x), din),
            targets: Samples::rows(Standardiser::new(&meta.target_norm).apply(&t), dout)
                .split_features(&meta.head_sizes),
        };
        let shape = spec.network.shape(&meta);
        let autodiff = trainer.device().clone();
        let net = shape.init(trainer.rng(), &autodiff);
        let (net, report) = trainer.fit(net, &data)?;
        Ok((Regressor::from_parts(meta, spec.network, net.valid(), device.clone()), report))
    }

    pub(crate) fn inputs(&self) -> usize {
        self.meta.inputs()
    }

    pub(crate) fn outputs(&self) -> usize {
        self.meta.outputs()
    }

    /// Predicts raw outputs for raw inputs (`n x inputs`, row-major), angles wrapped.
    pub(crate) fn predict(&self, x: &[f32]) -> Vec<f32> {
        let (din, dout) = (self.inputs(), self.outputs());
        let n = x.len() / din;
        let mut y = Vec::with_capacity(n * dout);
        for chunk in x.chunks(PREDICT_CHUNK * din) {
            let rows = chunk.len() / din;
            let xn = self.input.apply(chunk);
            let out = self.net.forward(Tensor::<2>::from_data(TensorData::new(xn, [rows, din]), &self.device));
            let out = out.into_data().try_into_vec::<f32>().expect("f32 outputs");
            for (xr, or) in chunk.chunks_exact(din).zip(out.chunks_exact(dout)) {
                for (j, &o) in or.iter().enumerate() {
                    let v = self.target.restore(j, o) + self.meta.skip[j].map_or(0.0, |i| xr[i]);
                    y.push(if self.meta.periodic[j] { wrap_angle(v as f64) as f32 } else { v });
                }
            }
        }
        y
    }
}
