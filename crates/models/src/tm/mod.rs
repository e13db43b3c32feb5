//! The trajectory model `TM: [s(0), s(T)] -> s(1..T)` (Eq. 4.7, Section 4.4), trained on
//! L_TM^(I) (Eq. 4.11) or on the FM/IM-aided L_TM^(II) (Alg. 4.2, Eq. 4.12).
//!
//! # What it computes
//! The inputs `[s(0), s(T)]` (`2 state_dim` columns, `<column>_start` and `<column>_goal`) are
//! standardised with the training episodes' mean and standard deviation, repeated at each of the
//! `L` steps ([`TmConfig::steps`], the thesis's `RepeatVector(40)`: no encoder, no learned initial
//! state), run through `n_r` fused LSTM or GRU layers of `d_r` units, then at every step through a
//! dense layer of `d_r` (tanh) and one head per state group (`Dense(20, tanh) -> linear`).
//!
//! Targets: each episode's `s(1..T)` edge-padded to `L` ([`TrajectorySet`]); with
//! [`TmConfig::predict_delta`] (the default) a head's target at step `t` is its group's change
//! `s(t) - s(0)` (angles wrapped), otherwise `s(t)`; either way standardised per column with
//! the mean and standard deviation over every padded step of the training episodes (floored at
//! [`TmConfig::std_floor`]). L_TM^(I) is the mean over heads of each head's MSE over batch, steps
//! and columns on those standardised targets (Eq. 4.11 with Eq. 4.2 at each step). Predictions
//! come back in physical units: `s(0)` plus the de-standardised change, angles wrapped.
//!
//! Why its own type and not a [`crate::Model`]: `Model<S>` wraps the dense regressor (one `Net`
//! from a row of inputs to a row of outputs) and its save / load / export are written for that
//! network. The TM reuses what fits: the training core ([`crate::trainer`]), the dense `Net` (as
//! its time-distributed part), the checkpoint format and header (network kind
//! [`crate::NetworkKind::Recurrent`]), the normalisation record and the per-head metrics.

mod aided;
mod data;
mod net;
#[cfg(test)]
mod tests;

pub(crate) use aided::FrozenRegressor;
pub use data::{TrajectorySet, edge_pad};

use crate::checkpoint::{self, Header, ModelKind, NetworkHeader, NetworkKind};
use crate::config::{AidedConfig, TmConfig, TrainConfig};
use crate::error::{ModelError, Result, invalid};
use crate::fm::ForwardModel;
use crate::im::{ImKind, InverseModel};
use crate::metrics::{Metrics, group_errors};
use crate::model::check_layout;
use crate::regressor::RegressorMeta;
use crate::trainer::{Samples, Standardiser, TrainReport, Trainer, norm_stats};
use aided::{Aid, AidedTm};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::{Matrix, NormStats};
use causarm_layout::{Layout, wrap_angle};
use net::{TmBatch, TmNet, TmSamples, TmShape};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Episodes per forward pass when predicting or evaluating (bounds memory).
const PREDICT_CHUNK: usize = 512;

/// Burn's parameter paths of the TM as PyTorch names them: `rnn.weight_ih_l0`, ... for the
/// recurrent stack (`nn.LSTM` / `nn.GRU`), `trunk.0.weight`, `heads.{h}.layers.{j}.weight`
/// for the dense part (as the forward model's export).
const TORCH_NAMES: [(&str, &str); 2] =
    [(r"^(lstm|gru)\.layers\.(\d+)\.(weight_ih|weight_hh|bias_ih|bias_hh)$", "rnn.${3}_l${2}"), (r"^dense\.", "")];

/// A trajectory model's errors on a set of episodes, in physical units (m, rad on wrapped
/// differences, 1 for the magnet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TmMetrics {
    /// Over every padded step `1..L` of every episode (what L_TM^(I) averages): per head MAE and
    /// RMSE; `loss` is L_TM^(I) on the standardised targets (the training loss's scale).
    pub padded: Metrics,
    /// Over each episode's true steps `1..T` only (the padding tail left out); `loss` likewise.
    pub true_steps: Metrics,
    /// L_TM^(I) without normalisation, as the thesis's code computed it: the mean over heads of
    /// each head's MSE in physical units over the padded steps.
    pub loss_physical: f64,
    /// Episodes evaluated.
    pub episodes: usize,
}

impl TmMetrics {
    /// L_TM^(I) on standardised targets over the padded steps.
    pub fn loss(&self) -> f64 {
        self.padded.loss
    }
}

/// A trained (or loaded) trajectory model: `[s(0), s(T)] -> s^(1..L)` in physical units. Its
/// inputs are standardised, its targets are the standardised changes `s(t) - s(0)` (or states,
/// without [`TmConfig::predict_delta`]) over every padded step; L_TM^(I) is Eq. 4.11 on those.
///
/// ```
/// use causarm_dataset::{Matrix, Trajectory};
/// use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS};
/// use causarm_layout::{FeatureKind, Group, Layout};
/// use causarm_models::{RecurrentCell, TmConfig, TrainConfig, TrajectoryModel, TrajectorySet, default_device};
///
/// let layout = Layout {
///     state: vec![
///         Group::indexed(JOINTS, "theta_", 1, FeatureKind::Joint, "rad"),
///         Group::suffixed(EFFECTOR_POSITION, "ef_", &["x"], FeatureKind::Position, "m"),
///     ],
///     action: vec![Group::indexed(JOINTS, "a_", 1, FeatureKind::Joint, "rad")],
///     command: vec![],
/// };
/// // Episodes of 2 and 3 steps, edge-padded to L = 4.
/// let episode = |id: u64, states: Vec<f32>| {
///     let t = states.len() / 2 - 1;
///     let (states, actions) = (Matrix::new(t + 1, 2, states).unwrap(), Matrix::new(t, 1, vec![0.1; t]).unwrap());
///     Trajectory { episode: id, states, actions }
/// };
/// let data = TrajectorySet::from_trajectories(
///     &layout,
///     &[episode(0, vec![0.0, 0.0, 0.1, 0.05, 0.2, 0.1]), episode(1, vec![0.5, 0.2, 0.4, 0.15, 0.3, 0.1, 0.2, 0.05])],
///     4,
/// )?;
/// assert_eq!(data.lengths(), &[2, 3]);
///
/// let config =
///     TmConfig { cell: RecurrentCell::Gru, layers: 1, units: 8, head: vec![4], steps: 4, ..TmConfig::default() };
/// let train = TrainConfig { epochs: 3, batch_size: 2, ..TrainConfig::thesis_tm() };
/// let (tm, report) = TrajectoryModel::train(&data, &config, &train, &default_device(), &|_epoch, _loss| {})?;
/// assert_eq!(report.epoch_losses.len(), 3);
/// let plans = tm.predict(&data.starts(), &data.goals())?; // one L x state_dim plan per episode
/// assert_eq!((plans.len(), plans[0].rows(), plans[0].cols()), (2, 4, 2));
/// let metrics = tm.evaluate(&data)?; // per head, over the padded and the true steps
/// assert!(metrics.true_steps.mae(EFFECTOR_POSITION).is_finite());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct TrajectoryModel {
    config: TmConfig,
    layout: Layout,
    train: Option<TrainConfig>,
    meta: RegressorMeta,
    net: TmNet,
    device: Device,
}

/// The training samples of a set and the normalisation they were standardised with.
struct Prepared {
    meta: RegressorMeta,
    samples: TmSamples,
}

impl Prepared {
    fn new(data: &TrajectorySet, config: &TmConfig) -> Result<Self> {
        config.validate()?;
        let layout = data.layout();
        data.check(layout, config.steps)?;
        let sd = layout.state_dim();
        let cols: Vec<String> = layout.state_columns().into_iter().map(str::to_owned).collect();
        let mut input_columns: Vec<String> = cols.iter().map(|c| format!("{c}_start")).collect();
        input_columns.extend(cols.iter().map(|c| format!("{c}_goal")));
        let periodic: Vec<bool> = layout.state_kinds().into_iter().map(|k| k.is_periodic()).collect();
        let x = crate::model::hcat(data.start_values(), sd, data.goal_values(), sd);
        let t = targets(data, config.predict_delta, &periodic);
        let meta = RegressorMeta {
            input_norm: norm_stats(&x, &input_columns, config.std_floor),
            target_norm: norm_stats(&t, &cols, config.std_floor),
            head_sizes: layout.state.iter().map(|g| g.len()).collect(),
            skip: (0..sd).map(|i| config.predict_delta.then_some(i)).collect(),
            periodic,
        };
        let samples = samples(&meta, data, config.predict_delta);
        Ok(Prepared { meta, samples })
    }
}

/// `data` standardised with `meta` (targets: changes from `s(0)` with `delta`).
fn samples(meta: &RegressorMeta, data: &TrajectorySet, delta: bool) -> TmSamples {
    let sd = data.layout().state_dim();
    let x = crate::model::hcat(data.start_values(), sd, data.goal_values(), sd);
    let t = targets(data, delta, &meta.periodic);
    TmSamples {
        inputs: Samples::rows(Standardiser::new(&meta.input_norm).apply(&x), 2 * sd),
        targets: Samples::sequences(Standardiser::new(&meta.target_norm).apply(&t), data.steps(), sd)
            .split_features(&meta.head_sizes),
        starts: Samples::rows(data.start_values().to_vec(), sd),
        goals: Samples::rows(data.goal_values().to_vec(), sd),
    }
}

/// The raw targets `n x L x state_dim`: the padded states, minus `s(0)` with `delta` (angles
/// wrapped).
fn targets(data: &TrajectorySet, delta: bool, periodic: &[bool]) -> Vec<f32> {
    let (sd, l) = (data.layout().state_dim(), data.steps());
    let mut t = data.padded_values().to_vec();
    if delta {
        for (i, episode) in t.chunks_exact_mut(l * sd).enumerate() {
            let s0 = &data.start_values()[i * sd..(i + 1) * sd];
            for step in episode.chunks_exact_mut(sd) {
                for ((v, &s), &p) in step.iter_mut().zip(s0).zip(periodic) {
                    let d = *v - s;
                    *v = if p { wrap_angle(d as f64) as f32 } else { d };
                }
            }
        }
    }
    t
}

impl TrajectoryModel {
    /// Trains a TM on L_TM^(I) over every episode of `data` (whose [`TrajectorySet::steps`] must
    /// be [`TmConfig::steps`]). `progress(epoch, loss)` is called after each epoch.
    pub fn train(
        data: &TrajectorySet,
        config: &TmConfig,
        train: &TrainConfig,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(TrajectoryModel, TrainReport)> {
        Self::fit(data, None, config, train, None, device, progress)
    }

    /// [`TrajectoryModel::train`] (or, with `aid`, [`TrajectoryModel::train_aided`]) watching
    /// `watched` after every epoch: its L_TM^(I), standardised with the training set's
    /// normalisation, is the report's `watched_losses`, and with
    /// [`TrainConfig::early_stopping`] the loss training stops on. Watching changes nothing in
    /// the training itself: without early stopping the weights are those of the unwatched
    /// training, bit for bit.
    pub fn train_watched(
        data: &TrajectorySet,
        watched: &TrajectorySet,
        config: &TmConfig,
        train: &TrainConfig,
        aid: Option<(&ForwardModel, &InverseModel)>,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(TrajectoryModel, TrainReport)> {
        watched.check(data.layout(), config.steps)?;
        Self::fit(data, Some(watched), config, train, aid, device, progress)
    }

    /// Trains a TM with the FM/IM-aided scheme (Alg. 4.2): the first epoch on L_TM^(I), every
    /// later one on L_TM^(II) (Eq. 4.12) through the frozen `fm` and monolithic `im`, gradients
    /// flowing through both into the TM (see the notes of the loss). The report's
    /// `epoch_losses[0]` is L_TM^(I), the others L_TM^(II). With one epoch it trains exactly as
    /// [`TrajectoryModel::train`] (the same weights for the same seed).
    ///
    /// [`TmConfig::aided`] picks the loss after the first epoch: the default is the thesis's as
    /// written; [`AidedConfig::anchored`] re-anchors the chain at every step and adds L_TM^(I)
    /// (beyond the thesis; the report's `epoch_losses` are then that sum).
    pub fn train_aided(
        data: &TrajectorySet,
        config: &TmConfig,
        train: &TrainConfig,
        fm: &ForwardModel,
        im: &InverseModel,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(TrajectoryModel, TrainReport)> {
        Self::fit(data, None, config, train, Some((fm, im)), device, progress)
    }

    fn fit(
        data: &TrajectorySet,
        watched: Option<&TrajectorySet>,
        config: &TmConfig,
        train: &TrainConfig,
        aid: Option<(&ForwardModel, &InverseModel)>,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(TrajectoryModel, TrainReport)> {
        let prepared = Prepared::new(data, config)?;
        let watched = watched.map(|w| samples(&prepared.meta, w, config.predict_delta));
        let mut trainer = Trainer::new(train, device, progress)?;
        let net = Self::init(config, &prepared.meta, &mut trainer)?;
        let (net, report) = match aid {
            None => {
                let (net, report) = trainer.fit_watched(net, &prepared.samples, watched.as_ref())?;
                (net.valid(), report)
            }
            Some((fm, im)) => {
                let aid = Self::aid(&prepared.meta, data.layout(), config, fm, im, trainer.device())?;
                let model = AidedTm { tm: net, aid: Arc::new(aid), scheme: config.aided.clone() };
                let (model, report) = trainer.fit_watched(model, &prepared.samples, watched.as_ref())?;
                (model.tm.valid(), report)
            }
        };
        let model = TrajectoryModel {
            config: config.clone(),
            layout: data.layout().clone(),
            train: Some(train.clone()),
            meta: prepared.meta,
            net,
            device: device.clone(),
        };
        Ok((model, report))
    }

    fn init(config: &TmConfig, meta: &RegressorMeta, trainer: &mut Trainer<'_>) -> Result<TmNet> {
        let device = trainer.device().clone();
        TmShape::new(config).init(meta.inputs(), &meta.head_sizes, trainer.rng(), &device)
    }

    /// The frozen FM and IM on `device`, checked against the TM's layout.
    fn aid(
        meta: &RegressorMeta,
        layout: &Layout,
        config: &TmConfig,
        fm: &ForwardModel,
        im: &InverseModel,
        device: &Device,
    ) -> Result<Aid> {
        check_layout(layout, fm.layout())?;
        check_layout(layout, im.layout())?;
        if im.kind() != ImKind::Monolithic {
            return Err(invalid(
                "aided trajectory training",
                format!("needs the monolithic inverse model (Alg. 4.2 reads s'(t)), not a {:?} one", im.kind()),
            ));
        }
        let sd = layout.state_dim();
        let per_column = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 1, sd]), device);
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Ok(Aid {
            fm: fm.frozen(device),
            im: im.frozen(device)?,
            target_mean: per_column(f32s(&meta.target_norm.mean)),
            target_std: per_column(f32s(&meta.target_norm.std)),
            periodic: per_column(meta.periodic.iter().map(|&p| if p { 1.0 } else { 0.0 }).collect()),
            predict_delta: config.predict_delta,
            head_sizes: meta.head_sizes.clone(),
        })
    }

    /// The architecture.
    pub fn config(&self) -> &TmConfig {
        &self.config
    }

    /// The layout the model was trained on.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// `L`: the length of every predicted trajectory.
    pub fn steps(&self) -> usize {
        self.config.steps
    }

    /// The training configuration, when known (it is saved in checkpoints).
    pub fn train_config(&self) -> Option<&TrainConfig> {
        self.train.as_ref()
    }

    /// The device the model computes on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The mean and standard deviation of the inputs `[s(0), s(T)]` (training episodes).
    pub fn input_normalisation(&self) -> &NormStats {
        &self.meta.input_norm
    }

    /// The mean and standard deviation of the targets over every padded training step: of
    /// `s(t) - s(0)` with [`TmConfig::predict_delta`], else of `s(t)`.
    pub fn target_normalisation(&self) -> &NormStats {
        &self.meta.target_norm
    }

    /// Every weight and bias in module order (the dense part, then the recurrent stack).
    pub fn flat_weights(&self) -> Vec<f32> {
        self.net.flat_weights()
    }

    /// The planned states `s^(1..L)` from rows of starts `s(0)` and goals `s(T)` (both
    /// `n x state_dim`): one `L x state_dim` matrix per row, in physical units, angles wrapped.
    pub fn predict(&self, starts: &Matrix, goals: &Matrix) -> Result<Vec<Matrix>> {
        let sd = self.layout.state_dim();
        crate::model::check_matrix("starts", starts, sd)?;
        crate::model::check_matrix("goals", goals, sd)?;
        if starts.rows() != goals.rows() {
            return Err(ModelError::Shape { what: "goal rows".into(), expected: starts.rows(), got: goals.rows() });
        }
        let flat = self.predict_values(starts.as_slice(), goals.as_slice());
        let per = self.steps() * sd;
        Ok(flat.chunks_exact(per).map(|c| Matrix::new(self.steps(), sd, c.to_vec()).expect("L x state_dim")).collect())
    }

    /// `n x L x state_dim` predictions for row-major starts and goals (same row count, checked).
    fn predict_values(&self, starts: &[f32], goals: &[f32]) -> Vec<f32> {
        let (sd, l) = (self.layout.state_dim(), self.steps());
        let input = Standardiser::new(&self.meta.input_norm);
        let target = Standardiser::new(&self.meta.target_norm);
        let mut out = Vec::with_capacity(starts.len() * l);
        for (s0, goal) in starts.chunks(PREDICT_CHUNK * sd).zip(goals.chunks(PREDICT_CHUNK * sd)) {
            let rows = s0.len() / sd;
            let x = input.apply(&crate::model::hcat(s0, sd, goal, sd));
            let y = self.net.forward(Tensor::<2>::from_data(TensorData::new(x, [rows, 2 * sd]), &self.device));
            let y = y.into_data().try_into_vec::<f32>().expect("f32 outputs");
            for (i, episode) in y.chunks_exact(l * sd).enumerate() {
                let start = &s0[i * sd..(i + 1) * sd];
                for step in episode.chunks_exact(sd) {
                    for (j, &v) in step.iter().enumerate() {
                        let v = target.restore(j, v) + self.meta.skip[j].map_or(0.0, |c| start[c]);
                        out.push(if self.meta.periodic[j] { wrap_angle(v as f64) as f32 } else { v });
                    }
                }
            }
        }
        out
    }

    /// The planned states for every episode of `data` (`L x state_dim` each).
    pub fn predict_set(&self, data: &TrajectorySet) -> Result<Vec<Matrix>> {
        data.check(&self.layout, self.steps())?;
        self.predict(&data.starts(), &data.goals())
    }

    /// Errors on `data` against its padded trajectories, per head, over the padded steps and over
    /// the true steps only (see [`TmMetrics`]).
    pub fn evaluate(&self, data: &TrajectorySet) -> Result<TmMetrics> {
        data.check(&self.layout, self.steps())?;
        let (sd, l) = (self.layout.state_dim(), self.steps());
        let pred = self.predict_values(data.start_values(), data.goal_values());
        let target = data.padded_values();
        let std = &self.meta.target_norm.std;
        let groups = &self.layout.state;
        let padded = group_errors(groups, &pred, target, std);
        let (mut p_true, mut t_true) = (Vec::new(), Vec::new());
        for (i, &len) in data.lengths().iter().enumerate() {
            let rows = i * l * sd..(i * l + len) * sd;
            p_true.extend_from_slice(&pred[rows.clone()]);
            t_true.extend_from_slice(&target[rows]);
        }
        let true_steps = group_errors(groups, &p_true, &t_true, std);
        let loss_physical = padded.groups.iter().map(|g| g.rmse * g.rmse).sum::<f64>() / groups.len() as f64;
        Ok(TmMetrics { padded, true_steps, loss_physical, episodes: data.len() })
    }

    /// L_TM^(II) (Eq. 4.12) of the model's plans for `data`, through `fm` and the monolithic `im`,
    /// as the thesis writes it (whatever [`TmConfig::aided`] trained the model): the as-written
    /// aided training's loss, on these episodes.
    pub fn aided_loss(&self, data: &TrajectorySet, fm: &ForwardModel, im: &InverseModel) -> Result<f64> {
        self.aided_loss_with(data, fm, im, &AidedConfig::as_written())
    }

    /// The aided training's loss of `scheme` on `data` (L_TM^(II) of its chain plus its weight
    /// times L_TM^(I)): what [`TrajectoryModel::train_aided`] with `scheme` minimises after the
    /// first epoch.
    pub fn aided_loss_with(
        &self,
        data: &TrajectorySet,
        fm: &ForwardModel,
        im: &InverseModel,
        scheme: &AidedConfig,
    ) -> Result<f64> {
        scheme.validate()?;
        data.check(&self.layout, self.steps())?;
        let aid = AidedTm {
            tm: self.net.clone(),
            aid: Arc::new(Self::aid(&self.meta, &self.layout, &self.config, fm, im, &self.device)?),
            scheme: scheme.clone(),
        };
        let samples = samples(&self.meta, data, self.config.predict_delta);
        let mut total = 0.0;
        let order: Vec<usize> = (0..data.len()).collect();
        for rows in order.chunks(PREDICT_CHUNK) {
            let batch: TmBatch = crate::trainer::Batcher::batch(&samples, rows, &self.device);
            total += aid.aided_loss(batch).into_scalar::<f32>() as f64 * rows.len() as f64;
        }
        Ok(total / data.len() as f64)
    }

    /// The terms of L_TM^(II) step by step for any `plans` of `data`'s episodes (one
    /// `L x state_dim` matrix each, physical units: the model's own from
    /// [`TrajectoryModel::predict_set`], or the true padded trajectories to see what the truth
    /// scores), through `fm` and `im` with the chain of `anchor_every`
    /// ([`AidedConfig::anchor_every`]; `None` as written). Row `t - 1` of the `L x heads` result
    /// is, per state group, the mean over episodes and the group's columns of the squared
    /// difference of step `t` (plan against rectified state for `t < L`, last rectified state
    /// against the goal for `t = L`), standardised with this model's target standard deviations.
    /// The mean of all its entries is L_TM^(II) of the plans.
    pub fn aided_terms(
        &self,
        data: &TrajectorySet,
        plans: &[Matrix],
        fm: &ForwardModel,
        im: &InverseModel,
        anchor_every: Option<usize>,
    ) -> Result<Matrix> {
        AidedConfig { anchor_every, ..AidedConfig::as_written() }.validate()?;
        data.check(&self.layout, self.steps())?;
        let (sd, l, n) = (self.layout.state_dim(), self.steps(), data.len());
        if plans.len() != n {
            return Err(ModelError::Shape { what: "plans (one per episode)".into(), expected: n, got: plans.len() });
        }
        for p in plans {
            if p.rows() != l {
                return Err(ModelError::Shape { what: "plan steps (L)".into(), expected: l, got: p.rows() });
            }
            crate::model::check_matrix("plan", p, sd)?;
        }
        let aid = Self::aid(&self.meta, &self.layout, &self.config, fm, im, &self.device)?;
        let heads = &self.meta.head_sizes;
        let mut sums = vec![0.0f64; l * heads.len()];
        let order: Vec<usize> = (0..n).collect();
        for rows in order.chunks(PREDICT_CHUNK) {
            let b = rows.len();
            let gather = |f: &dyn Fn(usize) -> Vec<f32>| rows.iter().flat_map(|&i| f(i)).collect::<Vec<f32>>();
            let plan = gather(&|i| plans[i].as_slice().to_vec());
            let starts = gather(&|i| data.start_values()[i * sd..(i + 1) * sd].to_vec());
            let goals = gather(&|i| data.goal_values()[i * sd..(i + 1) * sd].to_vec());
            let t2 = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [b, sd]), &self.device);
            let plan = Tensor::<3>::from_data(TensorData::new(plan, [b, l, sd]), &self.device);
            let sq = aid.squared_terms(plan, t2(starts), t2(goals), anchor_every);
            let sq = sq.into_data().try_into_vec::<f32>().expect("f32 terms");
            for (k, values) in sq.chunks_exact(sd).enumerate() {
                let t = k % l;
                let mut start = 0;
                for (h, &g) in heads.iter().enumerate() {
                    sums[t * heads.len() + h] +=
                        values[start..start + g].iter().map(|&v| v as f64).sum::<f64>() / g as f64;
                    start += g;
                }
            }
        }
        let means = sums.into_iter().map(|s| (s / n as f64) as f32).collect();
        Ok(Matrix::new(l, heads.len(), means).expect("L x heads"))
    }

    fn header(&self) -> Header {
        Header {
            format: checkpoint::CHECKPOINT_FORMAT,
            kind: ModelKind::TrajectoryModel,
            crate_version: env!("CARGO_PKG_VERSION").to_owned(),
            layout: self.layout.clone(),
            config: serde_json::to_value(&self.config).expect("a TM config serialises"),
            train: self.train.clone(),
            regressor: self.meta.clone(),
            network: NetworkHeader::new(NetworkKind::Recurrent, &TmShape::new(&self.config)),
        }
    }

    /// Writes a checkpoint (weights, config, layout, normalisation; network kind `recurrent`)
    /// atomically to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::write(path.as_ref(), &self.header(), &self.net)
    }

    /// Loads a checkpoint written by [`TrajectoryModel::save`] onto `device`, refusing one of
    /// another model kind or network kind.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let bad = |reason: String| ModelError::BadCheckpoint { path: path.to_owned(), reason };
        let (header, weights) = checkpoint::read(path, ModelKind::TrajectoryModel, NetworkKind::Recurrent)?;
        let config: TmConfig =
            serde_json::from_value(header.config).map_err(|e| bad(format!("trajectory_model config: {e}")))?;
        let shape: TmShape = header.network.shape(path)?;
        if shape != TmShape::new(&config) {
            return Err(bad(format!("its network {shape:?} is not the one its config {config:?} describes")));
        }
        let meta = header.regressor;
        if meta.outputs() != header.layout.state_dim() || meta.inputs() != 2 * meta.outputs() {
            return Err(bad(format!(
                "{} inputs and {} outputs do not fit {} state columns",
                meta.inputs(),
                meta.outputs(),
                header.layout.state_dim()
            )));
        }
        // Drawn weights, overwritten by the checkpoint's.
        let empty = shape.init(meta.inputs(), &meta.head_sizes, &mut ChaCha8Rng::seed_from_u64(0), device)?;
        let net = checkpoint::load_weights(path, empty, weights)?;
        Ok(TrajectoryModel { config, layout: header.layout, train: header.train, meta, net, device: device.clone() })
    }

    /// [`TrajectoryModel::load`], refusing a checkpoint of another layout
    /// ([`ModelError::LayoutMismatch`]) or another trajectory length `steps` than the caller's
    /// ([`ModelError::Shape`]), naming both.
    pub fn load_for(path: impl AsRef<Path>, layout: &Layout, steps: usize, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let m = Self::load(path, device)?;
        check_layout(&m.layout, layout)?;
        if m.steps() != steps {
            return Err(ModelError::Shape {
                what: format!("trajectory length L of {} (the checkpoint's, then the one asked for)", path.display()),
                expected: m.steps(),
                got: steps,
            });
        }
        Ok(m)
    }

    /// Writes the weights as SafeTensors with PyTorch's names and layouts, the checkpoint header
    /// as JSON under the metadata key `causarm.header`: `rnn.weight_ih_l0` `[G d_r, 2 state_dim]`,
    /// `rnn.weight_hh_l0`, `rnn.bias_ih_l0`, `rnn.bias_hh_l0`, ... (an `nn.LSTM` / `nn.GRU` with
    /// `batch_first=True`), `trunk.0.weight` `[d_r, d_r]` and `.bias` (the time-distributed
    /// layer), `heads.{h}.layers.{j}.weight` / `.bias` (each head, in state-group order). The
    /// PyTorch module: `h = rnn(x_n.unsqueeze(1).repeat(1, L, 1))[0]`, `z = tanh(trunk[0](h))`,
    /// each head `layers[1](tanh(layers[0](z)))`, on inputs standardised with the header's
    /// `regressor.input_norm`, outputs de-standardised with `regressor.target_norm` (plus `s(0)`
    /// where `regressor.skip` says so).
    pub fn export_safetensors(&self, path: impl AsRef<Path>) -> Result<()> {
        checkpoint::export_safetensors_renamed(path.as_ref(), &self.header(), &self.net, &TORCH_NAMES)
    }
}
