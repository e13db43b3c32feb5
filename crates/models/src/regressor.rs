//! The engine under every model: a [`Net`] with its input and target normalisation, an optional
//! identity skip from inputs to outputs (the residual `s(t+1) = s(t) + delta`), and the training
//! loop (our own: Burn's `burn-train` would add a dashboard, metrics and a dataset crate we do not
//! need).
//!
//! Loss (Eq. 4.2): the mean over heads of each head's MSE on the normalised targets.

use crate::config::{Activation, OptimizerKind, TrainConfig};
use crate::error::{ModelError, Result};
use crate::net::{Net, NetShape};
use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::{NormStats, RunningStats};
use causarm_layout::wrap_angle;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Rows per forward pass when predicting (bounds memory on large inputs).
const PREDICT_CHUNK: usize = 16_384;

/// What a training run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Mean training loss (Eq. 4.2, normalised units) of each epoch.
    pub epoch_losses: Vec<f64>,
    /// Training transitions.
    pub samples: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Wall time of the training loop, seconds.
    pub wall_s: f64,
    /// Training throughput: samples x epochs / wall time.
    pub samples_per_s: f64,
    /// The CPU threads available to the backend.
    pub threads: usize,
}

impl TrainReport {
    /// The last epoch's loss.
    pub fn final_loss(&self) -> f64 {
        self.epoch_losses.last().copied().unwrap_or(f64::NAN)
    }
}

/// The static description of a regressor: its columns, heads, skip and normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// Hidden widths of the trunk and of each head.
    pub(crate) trunk: Vec<usize>,
    pub(crate) head_hidden: Vec<usize>,
    pub(crate) activation: Activation,
    /// Whether each head has a linear bypass from the (normalised) inputs.
    #[serde(default)]
    pub(crate) linear_skip: bool,
}

impl RegressorMeta {
    pub(crate) fn inputs(&self) -> usize {
        self.input_norm.columns.len()
    }

    pub(crate) fn outputs(&self) -> usize {
        self.target_norm.columns.len()
    }

    pub(crate) fn shape(&self) -> NetShape {
        NetShape {
            inputs: self.inputs(),
            trunk: self.trunk.clone(),
            head_hidden: self.head_hidden.clone(),
            head_outputs: self.head_sizes.clone(),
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
    pub(crate) trunk: Vec<usize>,
    pub(crate) head_hidden: Vec<usize>,
    pub(crate) activation: Activation,
    pub(crate) linear_skip: bool,
    pub(crate) std_floor: f64,
}

/// A trained (or loaded) network with its normalisation, on a plain (non-autodiff) device.
#[derive(Debug, Clone)]
pub(crate) struct Regressor {
    pub(crate) meta: RegressorMeta,
    pub(crate) net: Net,
    pub(crate) device: Device,
    in_mean: Vec<f32>,
    in_std: Vec<f32>,
    out_mean: Vec<f32>,
    out_std: Vec<f32>,
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

impl Regressor {
    pub(crate) fn from_parts(meta: RegressorMeta, net: Net, device: Device) -> Self {
        Regressor {
            in_mean: to_f32(&meta.input_norm.mean),
            in_std: to_f32(&meta.input_norm.std),
            out_mean: to_f32(&meta.target_norm.mean),
            out_std: to_f32(&meta.target_norm.std),
            meta,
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
        train.validate()?;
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
        let stats = |data: &[f32], d: usize, names: &[String]| {
            let mut rs = RunningStats::new(d);
            let mut row = vec![0.0f64; d];
            for r in data.chunks_exact(d) {
                for (o, &v) in row.iter_mut().zip(r) {
                    *o = v as f64;
                }
                rs.push(&row);
            }
            rs.finish(names.to_vec(), spec.std_floor)
        };
        let meta = RegressorMeta {
            input_norm: stats(x, din, &spec.input_columns),
            target_norm: stats(&t, dout, &spec.output_columns),
            head_sizes: spec.head_sizes.clone(),
            skip: spec.skip.clone(),
            periodic: spec.periodic.clone(),
            trunk: spec.trunk.clone(),
            head_hidden: spec.head_hidden.clone(),
            activation: spec.activation,
            linear_skip: spec.linear_skip,
        };
        let mut reg = Regressor::from_parts(
            meta,
            Net { trunk: vec![], heads: vec![], activation: spec.activation },
            device.clone(),
        );
        let xn = reg.normalise_inputs(x);
        let tn = reg.normalise_targets(&t);

        // Split the normalised targets by head once, so that a batch is a plain row gather.
        let mut head_targets: Vec<(usize, Vec<f32>)> = Vec::new();
        let mut start = 0;
        for &size in &spec.head_sizes {
            let mut v = Vec::with_capacity(n * size);
            for r in tn.chunks_exact(dout) {
                v.extend_from_slice(&r[start..start + size]);
            }
            head_targets.push((size, v));
            start += size;
        }

        let ad = device.clone().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(train.seed);
        let mut net = reg.meta.shape().init(&mut rng, &ad);
        let o = &train.optimizer;
        let mut optim: ModuleOptimizer = match o.kind {
            OptimizerKind::Adam => AdamConfig::new()
                .with_beta_1(o.beta_1 as f32)
                .with_beta_2(o.beta_2 as f32)
                .with_epsilon(o.epsilon as f32)
                .with_weight_decay((o.weight_decay > 0.0).then(|| WeightDecayConfig::new(o.weight_decay as f32)))
                .init(),
            OptimizerKind::AdamW => AdamWConfig::new()
                .with_beta_1(o.beta_1 as f32)
                .with_beta_2(o.beta_2 as f32)
                .with_epsilon(o.epsilon as f32)
                .with_weight_decay(o.weight_decay as f32)
                .init(),
        };

        let batch = train.batch_size.min(n);
        let steps_per_epoch = n.div_ceil(batch);
        let total_steps = steps_per_epoch * train.epochs;
        let n_heads = spec.head_sizes.len() as f32;
        let mut order: Vec<usize> = (0..n).collect();
        let mut losses = Vec::with_capacity(train.epochs);
        let mut step = 0;
        let started = Instant::now();
        for epoch in 0..train.epochs {
            order.shuffle(&mut rng);
            let mut acc: Option<Tensor<1>> = None;
            for rows in order.chunks(batch) {
                let b = rows.len();
                let mut xb = Vec::with_capacity(b * din);
                for &r in rows {
                    xb.extend_from_slice(&xn[r * din..(r + 1) * din]);
                }
                let input = Tensor::<2>::from_data(TensorData::new(xb, [b, din]), &ad);
                let outs = net.forward_heads(input);
                let mut loss: Option<Tensor<1>> = None;
                for (out, (size, tv)) in outs.into_iter().zip(&head_targets) {
                    let mut tb = Vec::with_capacity(b * size);
                    for &r in rows {
                        tb.extend_from_slice(&tv[r * size..(r + 1) * size]);
                    }
                    let target = Tensor::<2>::from_data(TensorData::new(tb, [b, *size]), &ad);
                    let d = out - target;
                    let mse = (d.clone() * d).mean();
                    loss = Some(match loss {
                        None => mse,
                        Some(l) => l + mse,
                    });
                }
                let loss = loss.expect("at least one head").div_scalar(n_heads);
                let weighted = loss.clone().detach().mul_scalar(b as f32);
                acc = Some(match acc {
                    None => weighted,
                    Some(a) => a + weighted,
                });
                let grads = GradientsParams::from_grads(loss.backward(), &net);
                let lr = o.learning_rate * train.schedule.factor(step, total_steps);
                net = optim.step(lr, net, grads);
                step += 1;
            }
            let epoch_loss = acc.expect("at least one batch").into_scalar::<f32>() as f64 / n as f64;
            if !epoch_loss.is_finite() {
                return Err(ModelError::Diverged { epoch, loss: epoch_loss });
            }
            tracing::debug!(epoch, loss = epoch_loss, "epoch done");
            progress(epoch, epoch_loss);
            losses.push(epoch_loss);
        }
        let wall_s = started.elapsed().as_secs_f64();
        reg.net = net.valid();
        let report = TrainReport {
            epoch_losses: losses,
            samples: n,
            steps: total_steps,
            wall_s,
            samples_per_s: (n * train.epochs) as f64 / wall_s.max(1e-9),
            threads: rayon::current_num_threads(),
        };
        tracing::info!(samples = n, epochs = train.epochs, wall_s, final_loss = report.final_loss(), "trained");
        Ok((reg, report))
    }

    fn normalise_inputs(&self, x: &[f32]) -> Vec<f32> {
        normalise(x, &self.in_mean, &self.in_std)
    }

    fn normalise_targets(&self, t: &[f32]) -> Vec<f32> {
        normalise(t, &self.out_mean, &self.out_std)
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
            let xn = self.normalise_inputs(chunk);
            let out = self.net.forward(Tensor::<2>::from_data(TensorData::new(xn, [rows, din]), &self.device));
            let out = out.into_data().try_into_vec::<f32>().expect("f32 outputs");
            for (xr, or) in chunk.chunks_exact(din).zip(out.chunks_exact(dout)) {
                for (j, &o) in or.iter().enumerate() {
                    let v = o * self.out_std[j] + self.out_mean[j] + self.meta.skip[j].map_or(0.0, |i| xr[i]);
                    y.push(if self.meta.periodic[j] { wrap_angle(v as f64) as f32 } else { v });
                }
            }
        }
        y
    }
}

fn normalise(data: &[f32], mean: &[f32], std: &[f32]) -> Vec<f32> {
    let d = mean.len();
    let mut out = Vec::with_capacity(data.len());
    for r in data.chunks_exact(d) {
        for j in 0..d {
            out.push((r[j] - mean[j]) / std[j]);
        }
    }
    out
}
