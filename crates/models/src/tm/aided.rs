//! The FM/IM-aided loss L_TM^(II) (Alg. 4.2, Eq. 4.12) and the frozen forward and inverse models
//! it runs as differentiable tensor functions.
//!
//! For a batch the TM predicts `s^(1..L)` (physical units). The rectified trajectory starts at
//! `s~(0) = s(0)`; for `t = 1..L`: `a^(t-1) = IM[s~(t-1), s^'(t)]` (`s^'` without the joints),
//! `s~(t) = FM[s~(t-1), a^(t-1)]`. The loss is
//! `(sum_{i=1}^{L-1} L_FM[s^(i), s~(i)] + L_FM[s~(L), s(T)]) / L`, with `L_FM` Eq. 4.2 (the mean
//! over heads of each head's MSE) on differences (angles wrapped) divided by the TM's target
//! standard deviations: the scale of L_TM^(I). `T` of Alg. 4.2 is the padded length `L`: the
//! padded tail is a goal the plan must hold, and `s^(L)` (the TM's goal step) drives the last
//! action. Nothing is detached: gradients flow from both sides of every `L_FM` through the
//! frozen FM and IM into the TM; only the TM's parameters are trained (the FM and IM weights are
//! constants on the device).
//!
//! With exact models the rectified trajectory of a plan whose IM-visible part `s'` is right is
//! the true trajectory, and L_TM^(II) is L_TM^(I) (a unit test). With learned ones it is not
//! minimised by the truth: the true trajectories score a positive L_TM^(II) (L_TM^(I) = 0), as
//! the rectified chain drifts over the 40 steps (above all in the cubes' poses), and the cubes'
//! rotation changes, small in the data, weigh most once standardised.
//!
//! Where that comes from ([`crate::TrajectoryModel::aided_terms`] gives each step's term on any
//! trajectories): the terms grow with the step, and rolling the FM out with the *recorded*
//! actions instead of the IM's drifts as much, so the drift is the FM's multi-step error, not the
//! IM's actions fed back. Re-anchoring the chain on the plan ([`AidedConfig::anchor_every`])
//! bounds the roll-out.
//!
//! Beyond the thesis, [`AidedConfig`] re-anchors the chain and adds L_TM^(I); the scheme as
//! written stays the default and is what "L_TM^(II)" means in reports.

use crate::config::AidedConfig;
use crate::net::Net;
use crate::regressor::Regressor;
use crate::tm::net::{TmBatch, TmNet};
use crate::trainer::{Objective, mean_head_mse};
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};
use std::sync::Arc;

/// A row of `values` as a `[1, n]` tensor on `device` (a constant: no gradient).
fn row(values: Vec<f32>, device: &Device) -> Tensor<2> {
    let n = values.len();
    Tensor::from_data(TensorData::new(values, [1, n]), device)
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// `x` with the columns where `periodic` is 1 wrapped to [-pi, pi] (the offset is computed
/// without a gradient: wrapping is the identity almost everywhere).
pub(crate) fn wrap_periodic<const D: usize>(x: Tensor<D>, periodic: &Tensor<D>) -> Tensor<D> {
    let tau = std::f32::consts::TAU;
    let turns = x.clone().detach().div_scalar(tau).round() * periodic.clone();
    x - turns.mul_scalar(tau)
}

/// A trained regressor (the FM or the IM) as a function of tensors: standardise the inputs, run
/// the network, de-standardise, add the skipped inputs (the FM's `s(t)`), wrap angles; the same
/// numbers as [`Regressor::predict`], but differentiable with respect to the inputs. Its weights
/// do not require gradients.
#[derive(Debug, Clone)]
pub(crate) struct FrozenRegressor {
    pub(super) net: Net,
    second_columns: Option<Tensor<1, Int>>,
    in_mean: Tensor<2>,
    in_std: Tensor<2>,
    out_mean: Tensor<2>,
    out_std: Tensor<2>,
    skip: Option<(Tensor<1, Int>, Tensor<2>)>,
    periodic: Option<Tensor<2>>,
}

impl FrozenRegressor {
    /// `reg` on `device`; its inputs are `[first, second]`, or `[first, second[:, columns]]` with
    /// `second_columns`.
    pub(crate) fn new(reg: &Regressor, second_columns: Option<Vec<usize>>, device: &Device) -> Self {
        let meta = &reg.meta;
        let ints = |v: Vec<usize>| {
            let n = v.len();
            Tensor::<1, Int>::from_data(
                TensorData::new(v.into_iter().map(|c| c as i64).collect::<Vec<_>>(), [n]),
                device,
            )
        };
        let skip = meta.skip.iter().any(Option::is_some).then(|| {
            let idx = meta.skip.iter().map(|s| s.unwrap_or(0)).collect();
            let mask = meta.skip.iter().map(|s| if s.is_some() { 1.0 } else { 0.0 }).collect();
            (ints(idx), row(mask, device))
        });
        let periodic = meta
            .periodic
            .iter()
            .any(|&p| p)
            .then(|| row(meta.periodic.iter().map(|&p| if p { 1.0 } else { 0.0 }).collect(), device));
        FrozenRegressor {
            net: reg.net.clone().to_device(device).no_grad(),
            second_columns: second_columns.map(ints),
            in_mean: row(f32s(&meta.input_norm.mean), device),
            in_std: row(f32s(&meta.input_norm.std), device),
            out_mean: row(f32s(&meta.target_norm.mean), device),
            out_std: row(f32s(&meta.target_norm.std), device),
            skip,
            periodic,
        }
    }

    /// The prediction for `[batch, ..]` inputs `first` and `second`, in physical units.
    pub(crate) fn forward(&self, first: Tensor<2>, second: Tensor<2>) -> Tensor<2> {
        let second = match &self.second_columns {
            Some(c) => second.select(1, c.clone()),
            None => second,
        };
        let x = Tensor::cat(vec![first, second], 1);
        let xn = (x.clone() - self.in_mean.clone()) / self.in_std.clone();
        let mut y = self.net.forward(xn) * self.out_std.clone() + self.out_mean.clone();
        if let Some((idx, mask)) = &self.skip {
            y = y + x.select(1, idx.clone()) * mask.clone();
        }
        match &self.periodic {
            Some(p) => wrap_periodic(y, p),
            None => y,
        }
    }
}

/// What L_TM^(II) needs beside the TM: the frozen FM and IM, and the TM's own target scale.
#[derive(Debug, Clone)]
pub(crate) struct Aid {
    pub(crate) fm: FrozenRegressor,
    pub(crate) im: FrozenRegressor,
    /// The TM's target normalisation, `[1, 1, state_dim]`.
    pub(crate) target_mean: Tensor<3>,
    pub(crate) target_std: Tensor<3>,
    /// 1 for angle columns, `[1, 1, state_dim]`.
    pub(crate) periodic: Tensor<3>,
    /// Whether the TM predicts `s(t) - s(0)`.
    pub(crate) predict_delta: bool,
    pub(crate) head_sizes: Vec<usize>,
}

impl Aid {
    /// The TM's standardised output `[batch, L, state_dim]` as states in physical units (angles
    /// wrapped), given the starts `[batch, state_dim]`.
    pub(crate) fn physical(&self, y: Tensor<3>, starts: &Tensor<2>) -> Tensor<3> {
        let mut s = y * self.target_std.clone() + self.target_mean.clone();
        if self.predict_delta {
            s = s + starts.clone().unsqueeze_dim::<3>(1);
        }
        wrap_periodic(s, &self.periodic)
    }

    /// Alg. 4.2: the rectified states `s~(1..L)`, `[batch, L, state_dim]`, of the planned states
    /// `plan` (`[batch, L, state_dim]`, physical) from `starts`. With `anchor_every = Some(k)` the
    /// chain restarts from the plan's own state `s^(t-1)` at the steps `t = 1 + j k`, `j >= 1`
    /// ([`AidedConfig::anchor_every`]); `None` is Alg. 4.2 as written.
    pub(crate) fn rectify(&self, plan: &Tensor<3>, starts: Tensor<2>, anchor_every: Option<usize>) -> Tensor<3> {
        let [b, l, d] = plan.dims();
        let planned = |t: usize| plan.clone().narrow(1, t, 1).reshape([b, d]);
        let mut prev = starts;
        let mut out = Vec::with_capacity(l);
        for t in 0..l {
            // `t` is the 0-based index of s^(t+1); its predecessor is s~(t), or s^(t) on an anchor.
            if t > 0 && anchor_every.is_some_and(|k| t % k == 0) {
                prev = planned(t - 1);
            }
            let action = self.im.forward(prev.clone(), planned(t));
            let next = self.fm.forward(prev, action);
            out.push(next.clone());
            prev = next;
        }
        Tensor::stack(out, 1)
    }

    /// The squared standardised differences of Eq. 4.12, `[batch, L, state_dim]`: steps
    /// `1..L-1` compare the plan with its rectification, step `L` the last rectified state with
    /// the goal (angles wrapped, divided by the TM's target standard deviations).
    pub(crate) fn squared_terms(
        &self,
        plan: Tensor<3>,
        starts: Tensor<2>,
        goals: Tensor<2>,
        anchor_every: Option<usize>,
    ) -> Tensor<3> {
        let [b, l, d] = plan.dims();
        let rectified = self.rectify(&plan, starts, anchor_every);
        let reference = Tensor::cat(vec![plan.narrow(1, 0, l - 1), goals.reshape([b, 1, d])], 1);
        let diff = wrap_periodic(reference - rectified, &self.periodic) / self.target_std.clone();
        diff.clone() * diff
    }

    /// Eq. 4.12 for the plan `plan` (physical) of a batch with `starts` and `goals`: the mean over
    /// heads of each head's mean of [`Aid::squared_terms`].
    pub(crate) fn loss(
        &self,
        plan: Tensor<3>,
        starts: Tensor<2>,
        goals: Tensor<2>,
        anchor_every: Option<usize>,
    ) -> Tensor<1> {
        let sq = self.squared_terms(plan, starts, goals, anchor_every);
        let heads = self.head_sizes.len() as f32;
        let mut start = 0;
        let mut loss: Option<Tensor<1>> = None;
        for &g in &self.head_sizes {
            let mse = sq.clone().narrow(2, start, g).mean();
            loss = Some(match loss {
                None => mse,
                Some(acc) => acc + mse,
            });
            start += g;
        }
        loss.expect("at least one head").div_scalar(heads)
    }
}

/// The TM trained on L_TM^(I) in the first epoch and on the aided loss of `scheme` after it
/// (Alg. 4.2 with [`AidedConfig::as_written`]).
#[derive(Module, Debug)]
pub(crate) struct AidedTm {
    pub(crate) tm: TmNet,
    #[module(skip)]
    pub(crate) aid: Arc<Aid>,
    #[module(skip)]
    pub(crate) scheme: AidedConfig,
}

impl AidedTm {
    /// The aided loss of a batch: L_TM^(II) of `scheme`'s chain, plus
    /// [`AidedConfig::elementwise_weight`] times L_TM^(I) (one forward pass of the TM for both).
    pub(crate) fn aided_loss(&self, batch: TmBatch) -> Tensor<1> {
        let heads = self.tm.forward_heads(batch.inputs);
        let y = if heads.len() == 1 { heads[0].clone() } else { Tensor::cat(heads.clone(), 2) };
        let plan = self.aid.physical(y, &batch.starts);
        let aided = self.aid.loss(plan, batch.starts, batch.goals, self.scheme.anchor_every);
        let w = self.scheme.elementwise_weight;
        if w == 0.0 { aided } else { aided + mean_head_mse(heads, batch.targets).mul_scalar(w as f32) }
    }
}

impl Objective for AidedTm {
    type Batch = TmBatch;

    fn loss(&self, batch: TmBatch) -> Tensor<1> {
        self.aided_loss(batch)
    }

    fn loss_at(&self, batch: TmBatch, epoch: usize) -> Tensor<1> {
        if epoch == 0 { self.tm.loss(batch) } else { self.aided_loss(batch) }
    }

    /// L_TM^(I), whichever loss trains: the aided trainings' watched losses compare with the plain ones'.
    fn monitor(&self, batch: TmBatch) -> Tensor<1> {
        self.tm.loss(batch)
    }
}
