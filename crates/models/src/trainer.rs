//! The training core every model uses: normalisation, batches gathered from host buffers, the
//! optimiser, the learning-rate schedule, the epoch loop with its divergence check, progress and
//! determinism. A model plugs in through two small traits:
//!
//! * [`Batcher`]: training samples held on the host, gathered into a batch by index. [`HeadData`]
//!   is the one every model so far needs: normalised inputs and one target block per head, each
//!   sample a row `[features]` ([`Samples::rows`]) or a sequence `[steps, features]`
//!   ([`Samples::sequences`]); its batch is a [`HeadBatch`] of rank 2 or 3.
//! * [`Objective`]: a Burn module that maps a batch to its loss; [`mean_head_mse`] is Eq. 4.2 (and
//!   Eq. 4.11 for time-distributed heads: the MSE of a `[batch, time, features]` head is its mean
//!   over all three), summed in one order on every CPU (`trainer/loss.rs`).
//!
//! [`Trainer`] owns the seeded generator: a model draws its initial weights from
//! [`Trainer::rng`] first, then [`Trainer::fit`] shuffles with the same generator each epoch, so
//! the seed alone fixes the weights (Burn's global generator is never used).
//!
//! Our own loop rather than `burn-train`, which would add a dashboard, metrics and a dataset crate
//! we do not need.

use crate::config::{OptimizerConfig, OptimizerKind, TrainConfig};
use crate::error::{ModelError, Result};
use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::{NormStats, RunningStats};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

mod loss;
mod watch;

pub(crate) use loss::mean_head_mse;
pub use watch::EarlyStopping;
use watch::Watch;

/// What a training run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Mean training loss (Eq. 4.2, normalised units) of each epoch.
    pub epoch_losses: Vec<f64>,
    /// Training samples (transitions, or sequences for a sequence model).
    pub samples: usize,
    /// Optimiser steps taken.
    pub steps: usize,
    /// Wall time of the training loop, seconds.
    pub wall_s: f64,
    /// Training throughput: samples x epochs / wall time.
    pub samples_per_s: f64,
    /// The CPU threads available to the backend.
    pub threads: usize,
    /// Mean loss of each epoch on the watched data (never trained on), when a training watched
    /// some ([`Objective::monitor`]: for the trajectory models L_TM^(I)); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub watched_losses: Vec<f64>,
    /// With [`TrainConfig::early_stopping`]: the epoch (0-based) whose weights were kept, the one
    /// of the lowest watched loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_epoch: Option<usize>,
}

impl TrainReport {
    /// The last epoch's loss.
    pub fn final_loss(&self) -> f64 {
        self.epoch_losses.last().copied().unwrap_or(f64::NAN)
    }
}

/// The mean and standard deviation (floored at `std_floor`) of each of the `columns` of row-major
/// `data`. A sequence buffer is measured the same way: each time step is a row.
pub(crate) fn norm_stats(data: &[f32], columns: &[String], std_floor: f64) -> NormStats {
    let d = columns.len();
    let mut rs = RunningStats::new(d);
    let mut row = vec![0.0f64; d];
    for r in data.chunks_exact(d) {
        for (o, &v) in row.iter_mut().zip(r) {
            *o = v as f64;
        }
        rs.push(&row);
    }
    rs.finish(columns.to_vec(), std_floor)
}

/// Per-column standardisation `(x - mean) / std` in `f32`, from statistics in `f64` (those saved
/// in checkpoints).
#[derive(Debug, Clone)]
pub(crate) struct Standardiser {
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Standardiser {
    pub(crate) fn new(stats: &NormStats) -> Self {
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect();
        Standardiser { mean: f32s(&stats.mean), std: f32s(&stats.std) }
    }

    /// `(x - mean) / std` of each value of row-major `data`.
    pub(crate) fn apply(&self, data: &[f32]) -> Vec<f32> {
        let d = self.mean.len();
        let mut out = Vec::with_capacity(data.len());
        for r in data.chunks_exact(d) {
            for ((&x, &m), &s) in r.iter().zip(&self.mean).zip(&self.std) {
                out.push((x - m) / s);
            }
        }
        out
    }

    /// `v * std + mean` of column `j`: a standardised value back in raw units.
    pub(crate) fn restore(&self, j: usize, v: f32) -> f32 {
        v * self.std[j] + self.mean[j]
    }
}

/// Training samples on the host, each a contiguous block of one shape: a row `[features]` or a
/// sequence `[steps, features]`. A batch of them is a tensor `[batch, ..shape]`.
#[derive(Debug, Clone)]
pub(crate) struct Samples {
    values: Vec<f32>,
    shape: Vec<usize>,
    size: usize,
}

impl Samples {
    /// Row-major `n x width` values: `n` samples of shape `[width]`.
    pub(crate) fn rows(values: Vec<f32>, width: usize) -> Self {
        Self::of_shape(values, vec![width])
    }

    /// `n x steps x width` values, sample-major then time-major: `n` sequences `[steps, width]`.
    pub(crate) fn sequences(values: Vec<f32>, steps: usize, width: usize) -> Self {
        Self::of_shape(values, vec![steps, width])
    }

    fn of_shape(values: Vec<f32>, shape: Vec<usize>) -> Self {
        let size = shape.iter().product();
        debug_assert!(size > 0 && values.len().is_multiple_of(size), "{} values in samples of {shape:?}", values.len());
        Samples { values, shape, size }
    }

    /// Number of samples.
    pub(crate) fn len(&self) -> usize {
        self.values.len().checked_div(self.size).unwrap_or(0)
    }

    /// The last dimension (features) cut into consecutive blocks of `widths` (one per head): the
    /// same samples, each block its own buffer.
    pub(crate) fn split_features(&self, widths: &[usize]) -> Vec<Samples> {
        let d = *self.shape.last().expect("samples have a feature dimension");
        debug_assert_eq!(widths.iter().sum::<usize>(), d);
        let mut start = 0;
        widths
            .iter()
            .map(|&w| {
                let mut v = Vec::with_capacity(self.values.len() / d * w);
                for r in self.values.chunks_exact(d) {
                    v.extend_from_slice(&r[start..start + w]);
                }
                start += w;
                let mut shape = self.shape.clone();
                *shape.last_mut().expect("a feature dimension") = w;
                Samples::of_shape(v, shape)
            })
            .collect()
    }

    /// The samples at `indices`, in that order, as a `[indices.len(), ..shape]` tensor.
    pub(crate) fn gather<const D: usize>(&self, indices: &[usize], device: &Device) -> Tensor<D> {
        let mut v = Vec::with_capacity(indices.len() * self.size);
        for &i in indices {
            v.extend_from_slice(&self.values[i * self.size..(i + 1) * self.size]);
        }
        let mut shape = Vec::with_capacity(D);
        shape.push(indices.len());
        shape.extend_from_slice(&self.shape);
        Tensor::<D>::from_data(TensorData::new(v, shape), device)
    }
}

/// Training data gathered into batches by sample index.
pub(crate) trait Batcher {
    /// What one optimiser step consumes.
    type Batch;
    /// Number of samples.
    fn len(&self) -> usize;
    /// The batch of the samples at `indices` (in that order), on `device`.
    fn batch(&self, indices: &[usize], device: &Device) -> Self::Batch;
}

/// A Burn module the training core can fit: the loss of a batch (a scalar tensor).
pub(crate) trait Objective: Module {
    /// The batch it reads.
    type Batch;
    /// The batch's loss, to be minimised.
    fn loss(&self, batch: Self::Batch) -> Tensor<1>;

    /// The batch's loss in epoch `epoch` (0-based): [`Objective::loss`] unless the objective
    /// changes over training (the trajectory model's L_TM^(II) follows one epoch of L_TM^(I)).
    fn loss_at(&self, batch: Self::Batch, epoch: usize) -> Tensor<1> {
        let _ = epoch;
        self.loss(batch)
    }

    /// The loss reported on watched data after each epoch, the same in every epoch (so that
    /// epochs and trainings compare): [`Objective::loss`] unless the objective says otherwise.
    fn monitor(&self, batch: Self::Batch) -> Tensor<1> {
        self.loss(batch)
    }
}

/// Normalised inputs and one block of normalised targets per head, rank `D` per batch (2: rows,
/// 3: sequences).
#[derive(Debug, Clone)]
pub(crate) struct HeadData<const D: usize> {
    pub(crate) inputs: Samples,
    pub(crate) targets: Vec<Samples>,
}

/// A batch of [`HeadData`]: inputs `[batch, ..]` and each head's targets.
#[derive(Debug, Clone)]
pub(crate) struct HeadBatch<const D: usize> {
    pub(crate) inputs: Tensor<D>,
    pub(crate) targets: Vec<Tensor<D>>,
}

impl<const D: usize> Batcher for HeadData<D> {
    type Batch = HeadBatch<D>;

    fn len(&self) -> usize {
        self.inputs.len()
    }

    fn batch(&self, indices: &[usize], device: &Device) -> HeadBatch<D> {
        HeadBatch {
            inputs: self.inputs.gather(indices, device),
            targets: self.targets.iter().map(|t| t.gather(indices, device)).collect(),
        }
    }
}

impl OptimizerConfig {
    /// Burn's optimiser for these settings.
    pub(crate) fn build(&self) -> ModuleOptimizer {
        match self.kind {
            OptimizerKind::Adam => AdamConfig::new()
                .with_beta_1(self.beta_1 as f32)
                .with_beta_2(self.beta_2 as f32)
                .with_epsilon(self.epsilon as f32)
                .with_weight_decay((self.weight_decay > 0.0).then(|| WeightDecayConfig::new(self.weight_decay as f32)))
                .init(),
            OptimizerKind::AdamW => AdamWConfig::new()
                .with_beta_1(self.beta_1 as f32)
                .with_beta_2(self.beta_2 as f32)
                .with_epsilon(self.epsilon as f32)
                .with_weight_decay(self.weight_decay as f32)
                .init(),
        }
    }
}

impl TrainConfig {
    /// The learning rate at optimiser step `step` of `total`: the configured rate times the
    /// schedule's factor.
    pub(crate) fn learning_rate(&self, step: usize, total: usize) -> f64 {
        self.optimizer.learning_rate * self.schedule.factor(step, total)
    }
}

/// One training run: the checked settings, the seeded generator, the autodiff device and the
/// progress callback.
pub(crate) struct Trainer<'a> {
    config: &'a TrainConfig,
    rng: ChaCha8Rng,
    device: Device,
    progress: &'a dyn Fn(usize, f64),
}

impl<'a> Trainer<'a> {
    /// Checks `config` and seeds the generator with [`TrainConfig::seed`]; training runs on the
    /// autodiff version of `device`. `progress(epoch, loss)` is called after each epoch.
    pub(crate) fn new(config: &'a TrainConfig, device: &Device, progress: &'a dyn Fn(usize, f64)) -> Result<Self> {
        config.validate()?;
        Ok(Trainer { config, rng: ChaCha8Rng::seed_from_u64(config.seed), device: device.clone().autodiff(), progress })
    }

    /// The generator to draw the initial weights from (before [`Trainer::fit`] shuffles with it).
    pub(crate) fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    /// The autodiff device the model must be built on.
    pub(crate) fn device(&self) -> &Device {
        &self.device
    }

    /// Trains `model` on `data`: each epoch shuffles the samples, cuts them into batches of
    /// [`TrainConfig::batch_size`] (the last may be smaller) and takes one optimiser step per
    /// batch. The epoch's loss is the sample-weighted mean of its batches' losses; a non-finite one
    /// stops training with [`ModelError::Diverged`]. Returns the trained module, still on the
    /// autodiff device (call `valid()` for inference).
    pub(crate) fn fit<M, B>(self, model: M, data: &B) -> Result<(M, TrainReport)>
    where
        M: Objective,
        B: Batcher<Batch = M::Batch>,
    {
        self.fit_watched(model, data, None)
    }

    /// [`Trainer::fit`], and after each epoch the model's [`Objective::monitor`] loss on
    /// `watched` (never trained on; the report's `watched_losses`). With
    /// [`TrainConfig::early_stopping`] training stops once that loss has not improved for its
    /// patience, and the weights of the best epoch are returned; early stopping without watched
    /// data is an error.
    pub(crate) fn fit_watched<M, B>(mut self, model: M, data: &B, watched: Option<&B>) -> Result<(M, TrainReport)>
    where
        M: Objective,
        B: Batcher<Batch = M::Batch>,
    {
        let n = data.len();
        if n == 0 {
            return Err(ModelError::Empty("no samples to train on".into()));
        }
        let train = self.config;
        let mut watch = Watch::new(train.early_stopping, watched, train.batch_size)?;
        let mut optim = train.optimizer.build();
        let batch = train.batch_size.min(n);
        let total_steps = n.div_ceil(batch) * train.epochs;
        let mut model = model;
        let mut order: Vec<usize> = (0..n).collect();
        let mut losses = Vec::with_capacity(train.epochs);
        let mut step = 0;
        let started = Instant::now();
        for epoch in 0..train.epochs {
            order.shuffle(&mut self.rng);
            let mut acc: Option<Tensor<1>> = None;
            for rows in order.chunks(batch) {
                let loss = model.loss_at(data.batch(rows, &self.device), epoch);
                let weighted = loss.clone().detach().mul_scalar(rows.len() as f32);
                acc = Some(match acc {
                    None => weighted,
                    Some(a) => a + weighted,
                });
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                model = optim.step(train.learning_rate(step, total_steps), model, grads);
                step += 1;
            }
            let epoch_loss = acc.expect("at least one batch").into_scalar::<f32>() as f64 / n as f64;
            if !epoch_loss.is_finite() {
                return Err(ModelError::Diverged { epoch, loss: epoch_loss });
            }
            tracing::debug!(epoch, loss = epoch_loss, "epoch done");
            (self.progress)(epoch, epoch_loss);
            losses.push(epoch_loss);
            if watch.after_epoch(&model, epoch, &self.device) {
                break;
            }
        }
        let wall_s = started.elapsed().as_secs_f64();
        let epochs_run = losses.len();
        let (model, watched_losses, best_epoch) = watch.finish(model);
        let report = TrainReport {
            epoch_losses: losses,
            samples: n,
            steps: n.div_ceil(batch) * epochs_run,
            wall_s,
            samples_per_s: (n * epochs_run) as f64 / wall_s.max(1e-9),
            threads: rayon::current_num_threads(),
            watched_losses,
            best_epoch,
        };
        tracing::info!(samples = n, epochs = epochs_run, wall_s, final_loss = report.final_loss(), "trained");
        Ok((model, report))
    }
}

#[cfg(test)]
mod tests {
    //! The core on a model it was not written for: a sequence regressor whose batches are
    //! `[batch, time, features]`, with two time-distributed heads (as the trajectory model will
    //! have), fitted by the same [`Trainer`].
    use super::*;
    use burn::nn::Linear;

    /// Two dense time-distributed heads over a shared dense layer, applied at every step.
    #[derive(Module, Debug)]
    struct ToySequenceModel {
        shared: Linear,
        heads: Vec<Linear>,
    }

    impl Objective for ToySequenceModel {
        type Batch = HeadBatch<3>;

        fn loss(&self, batch: HeadBatch<3>) -> Tensor<1> {
            let h = self.shared.forward(batch.inputs).tanh();
            let outs = self.heads.iter().map(|l| l.forward(h.clone())).collect();
            mean_head_mse(outs, batch.targets)
        }
    }

    fn linear(rng: &mut ChaCha8Rng, i: usize, o: usize, device: &Device) -> Linear {
        use burn::module::Param;
        use rand::Rng;
        let limit = (6.0 / (i + o) as f64).sqrt() as f32;
        let w: Vec<f32> = (0..i * o).map(|_| rng.random_range(-limit..limit)).collect();
        Linear {
            weight: Param::from_data(TensorData::new(w, [i, o]), device),
            bias: Some(Param::from_data(TensorData::new(vec![0.0f32; o], [o]), device)),
        }
    }

    /// Sequences of `steps` inputs `[u, v]` with targets `[u + v]` and `[u - v, 2u]` at each step.
    fn toy_data(n: usize, steps: usize) -> HeadData<3> {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for s in 0..n {
            for t in 0..steps {
                let u = ((s * 7 + t * 3) % 11) as f32 / 5.5 - 1.0;
                let v = ((s * 5 + t) % 13) as f32 / 6.5 - 1.0;
                x.extend([u, v]);
                y.extend([u + v, u - v, 2.0 * u]);
            }
        }
        let targets = Samples::sequences(y, steps, 3);
        HeadData { inputs: Samples::sequences(x, steps, 2), targets: targets.split_features(&[1, 2]) }
    }

    /// A model of `hidden` shared units drawn from the trainer's generator, fitted on `data`.
    fn fit(config: &TrainConfig, hidden: usize, data: &HeadData<3>) -> Result<(ToySequenceModel, TrainReport)> {
        let mut trainer = Trainer::new(config, &crate::default_device(), &|_, _| {})?;
        let device = trainer.device().clone();
        let rng = trainer.rng();
        let model = ToySequenceModel {
            shared: linear(rng, 2, hidden, &device),
            heads: vec![linear(rng, hidden, 1, &device), linear(rng, hidden, 2, &device)],
        };
        trainer.fit(model, data)
    }

    fn train(seed: u64) -> (ToySequenceModel, TrainReport) {
        let config = TrainConfig { epochs: 40, batch_size: 8, seed, ..TrainConfig::default() };
        fit(&config, 16, &toy_data(40, 6)).unwrap()
    }

    fn weights(m: &ToySequenceModel) -> Vec<f32> {
        let mut v = Vec::new();
        for l in std::iter::once(&m.shared).chain(&m.heads) {
            v.extend(l.weight.val().into_data().try_to_vec::<f32>().unwrap());
        }
        v
    }

    #[test]
    fn the_core_fits_a_sequence_model_with_time_distributed_heads() {
        let data = toy_data(40, 6);
        let batch = data.batch(&[3, 0], &crate::default_device());
        assert_eq!(batch.inputs.dims(), [2, 6, 2]);
        assert_eq!(batch.targets[0].dims(), [2, 6, 1]);
        assert_eq!(batch.targets[1].dims(), [2, 6, 2]);
        // Sample 3, step 0: u = 21 % 11 / 5.5 - 1, v = 15 % 13 / 6.5 - 1; its targets follow.
        let x = batch.inputs.into_data().try_to_vec::<f32>().unwrap();
        let t1 = batch.targets[1].clone().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(t1[0], x[0] - x[1]);
        assert_eq!(t1[1], 2.0 * x[0]);

        let (model, report) = train(1);
        assert_eq!(report.samples, 40);
        assert_eq!(report.steps, 40 * 5);
        assert!(report.final_loss() < 0.05 * report.epoch_losses[0], "{:?}", report.epoch_losses);
        // Seeded: the same seed gives the same weights, another seed others.
        assert_eq!(weights(&model), weights(&train(1).0));
        assert_ne!(weights(&model), weights(&train(2).0));
    }

    /// The toy data with every target negated: a model fitting the toy data gets worse on them.
    fn contrary(data: &HeadData<3>) -> HeadData<3> {
        let mut c = data.clone();
        for t in &mut c.targets {
            t.values.iter_mut().for_each(|v| *v = -*v);
        }
        c
    }

    fn fit_watched(config: &TrainConfig, data: &HeadData<3>, watched: &HeadData<3>) -> (ToySequenceModel, TrainReport) {
        let mut trainer = Trainer::new(config, &crate::default_device(), &|_, _| {}).unwrap();
        let device = trainer.device().clone();
        let rng = trainer.rng();
        let model = ToySequenceModel {
            shared: linear(rng, 2, 16, &device),
            heads: vec![linear(rng, 16, 1, &device), linear(rng, 16, 2, &device)],
        };
        trainer.fit_watched(model, data, Some(watched)).unwrap()
    }

    /// The mean loss of `model` on `data` in one batch.
    fn loss_on(model: &ToySequenceModel, data: &HeadData<3>) -> f64 {
        let rows: Vec<usize> = (0..data.len()).collect();
        model.loss(data.batch(&rows, &crate::default_device())).into_scalar::<f32>() as f64
    }

    #[test]
    fn watching_records_each_epochs_loss_and_changes_no_weight() {
        let config = TrainConfig { epochs: 40, batch_size: 8, seed: 1, ..TrainConfig::default() };
        let (data, held) = (toy_data(40, 6), toy_data(12, 6));
        let (model, report) = fit_watched(&config, &data, &held);
        assert_eq!(report.watched_losses.len(), 40);
        assert_eq!(report.best_epoch, None);
        let last = *report.watched_losses.last().unwrap();
        assert!(last < 0.1 * report.watched_losses[0], "{:?}", report.watched_losses);
        // The last entry is the returned model's loss on the watched data (batches of 8 there).
        assert!((loss_on(&model, &held) - last).abs() < 1e-5 * last.max(1e-3), "{} vs {last}", loss_on(&model, &held));
        assert_eq!(weights(&model), weights(&train(1).0), "watching changed the training");
    }

    #[test]
    fn early_stopping_keeps_the_best_epochs_weights() {
        let stopping = Some(EarlyStopping { patience: 3 });
        let config =
            TrainConfig { epochs: 40, batch_size: 8, seed: 1, early_stopping: stopping, ..TrainConfig::default() };
        let data = toy_data(40, 6);
        let held = contrary(&data);
        let (model, report) = fit_watched(&config, &data, &held);
        let best = report.best_epoch.expect("a best epoch");
        let w = &report.watched_losses;
        assert!(report.epoch_losses.len() < 40, "never stopped: {w:?}");
        assert_eq!(report.epoch_losses.len(), best + 3 + 1, "stopped {} epochs after the best", w.len() - 1 - best);
        assert!(w.iter().enumerate().all(|(e, &l)| e == best || l >= w[best]), "{best}: {w:?}");
        assert!(
            (loss_on(&model, &held) - w[best]).abs() < 1e-5 * w[best],
            "the best epoch's weights are not the ones returned"
        );
        // Without data to watch, early stopping is refused by name.
        let mut trainer = Trainer::new(&config, &crate::default_device(), &|_, _| {}).unwrap();
        let device = trainer.device().clone();
        let rng = trainer.rng();
        let model = ToySequenceModel {
            shared: linear(rng, 2, 4, &device),
            heads: vec![linear(rng, 4, 1, &device), linear(rng, 4, 2, &device)],
        };
        let err = trainer.fit_watched(model, &data, None).unwrap_err();
        assert!(err.to_string().contains("train.early_stopping"), "{err}");
        let zero = TrainConfig { early_stopping: Some(EarlyStopping { patience: 0 }), ..TrainConfig::default() };
        assert!(zero.validate().unwrap_err().to_string().contains("patience"));
    }

    #[test]
    fn a_diverging_loss_is_an_error_naming_the_epoch() {
        let config = TrainConfig { epochs: 3, batch_size: 4, ..TrainConfig::default() };
        let mut data = toy_data(8, 3);
        data.inputs.values[5] = f32::NAN;
        let err = fit(&config, 4, &data).unwrap_err();
        assert!(matches!(err, ModelError::Diverged { epoch: 0, .. }), "{err}");
    }

    #[test]
    fn standardised_values_come_back() {
        let cols = vec!["a".to_owned(), "b".to_owned()];
        let stats = norm_stats(&[1.0, 10.0, 3.0, 10.0], &cols, 1e-6);
        assert_eq!(stats.mean, vec![2.0, 10.0]);
        let s = Standardiser::new(&stats);
        assert_eq!(s.apply(&[2.0, 10.0]), vec![0.0, 0.0]);
        assert_eq!(s.restore(0, 1.0), 3.0);
    }
}
