//! Inverse models `IM: [s(t), s(t+1)] -> a(t)` (Eq. 4.3) and the thesis's two ways around the
//! circular dependence on `theta(t+1)` (Section 4.2):
//!
//! * [`ImKind::Monolithic`]: `[s(t), s'(t+1)] -> a(t)`, where `s'` is `s` without the `joints` group.
//! * [`ImKind::Base`]: the full `[s(t), s(t+1)] -> a(t)`, trained with the true `theta(t+1)`; at
//!   inference `theta(t+1)` comes from a [`ThetaSource`]: the pre-network (the assembly,
//!   [`ImAssembly`]), zeros, or values sampled from the data (the thesis's two baselines).
//! * [`ImKind::PreNetwork`]: `[s(t), s'(t+1)] -> theta(t+1)`.

use crate::checkpoint::ModelKind;
use crate::config::{ImConfig, TrainConfig};
use crate::error::{ModelError, Result};
use crate::metrics::Metrics;
use crate::model::{Model, ModelSpec, check_layout, check_matrix};
use crate::regressor::{DenseSpec, Regressor, RegressorSpec};
use crate::tm::FrozenRegressor;
use crate::trainer::TrainReport;
use burn::tensor::Device;
use causarm_dataset::{Matrix, Transitions};
use causarm_layout::groups::JOINTS;
use causarm_layout::{Group, Layout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Which inverse network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImKind {
    /// `[s(t), s'(t+1)] -> a(t)`.
    Monolithic,
    /// `[s(t), s(t+1)] -> a(t)`, the full next state.
    Base,
    /// `[s(t), s'(t+1)] -> theta(t+1)`.
    PreNetwork,
}

/// Where the base IM's `theta(t+1)` comes from at inference.
#[derive(Debug, Clone, Copy)]
pub enum ThetaSource<'a> {
    /// The true `theta(t+1)` of the data (the training condition; not available when planning).
    True,
    /// `theta(t+1) = 0` (a thesis baseline).
    Zero,
    /// Each `theta_i(t+1)` drawn independently from the `theta_i(t+1)` of a random transition of
    /// `pool` (a thesis baseline).
    Sampled {
        /// The transitions to sample from (e.g. the training fold).
        pool: &'a Transitions,
        /// Seeds the draws.
        seed: u64,
    },
    /// The pre-network's prediction (the assembly).
    PreNetwork(&'a InverseModel),
}

/// A trained inverse model of an [`ImKind`]. Accessors, checkpoints and exports are those of
/// every [`Model`].
pub type InverseModel = Model<ImSpec>;

/// What an inverse model is: which network, and its architecture (a checkpoint's `config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImSpec {
    /// Which inverse network.
    pub kind: ImKind,
    /// Its architecture.
    pub config: ImConfig,
}

impl ModelSpec for ImSpec {
    const KIND: ModelKind = ModelKind::InverseModel;
}

/// The `joints` state group (which an inverse model cannot see at inference) and its columns.
fn joints(layout: &Layout) -> Result<(&Group, Range<usize>)> {
    Ok(layout.require_state(JOINTS)?)
}

fn joints_range(layout: &Layout) -> Result<Range<usize>> {
    Ok(joints(layout)?.1)
}

/// The next-state columns an IM of this kind reads: all, or all but the joints.
fn next_columns(kind: ImKind, layout: &Layout) -> Result<Vec<usize>> {
    let joints = joints_range(layout)?;
    Ok((0..layout.state_dim()).filter(|c| kind == ImKind::Base || !joints.contains(c)).collect())
}

impl Model<ImSpec> {
    /// Trains an inverse model of `kind` on `data`. `progress` is called after each epoch.
    pub fn train(
        kind: ImKind,
        data: &Transitions,
        config: &ImConfig,
        train: &TrainConfig,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(InverseModel, TrainReport)> {
        config.validate()?;
        let layout = data.layout.clone();
        let spec = Self::regressor_spec(kind, &layout, config)?;
        let x = Self::assemble(kind, &layout, data.states.as_slice(), data.next_states.as_slice())?;
        let y = match kind {
            ImKind::PreNetwork => data.next_states.columns(joints_range(&layout)?).into_vec(),
            _ => data.actions.as_slice().to_vec(),
        };
        let (reg, report) = Regressor::fit(spec, &x, &y, train, device, progress)?;
        let spec = ImSpec { kind, config: config.clone() };
        Ok((Model { spec, layout, train: Some(train.clone()), reg }, report))
    }

    fn regressor_spec(kind: ImKind, layout: &Layout, config: &ImConfig) -> Result<RegressorSpec> {
        let cols = layout.state_columns();
        let mut inputs: Vec<String> = cols.iter().map(|&c| c.to_owned()).collect();
        inputs.extend(next_columns(kind, layout)?.into_iter().map(|c| format!("{}_next", cols[c])));
        let (joints_group, joints) = joints(layout)?;
        let (outputs, periodic, skip): (Vec<String>, Vec<bool>, Vec<Option<usize>>) = match kind {
            ImKind::PreNetwork => {
                let kind = joints_group.kind;
                (
                    joints.clone().map(|c| format!("{}_next", cols[c])).collect(),
                    vec![kind.is_periodic(); joints.len()],
                    joints.clone().map(|c| config.residual.then_some(c)).collect(),
                )
            }
            _ => (
                layout.action_columns().into_iter().map(str::to_owned).collect(),
                layout.action.iter().flat_map(|g| std::iter::repeat_n(g.kind.is_periodic(), g.len())).collect(),
                vec![None; layout.action_dim()],
            ),
        };
        Ok(RegressorSpec {
            head_sizes: vec![outputs.len()],
            input_columns: inputs,
            output_columns: outputs,
            skip,
            periodic,
            network: DenseSpec {
                trunk: config.hidden.clone(),
                head_hidden: vec![],
                activation: config.activation,
                linear_skip: config.linear_skip,
            },
            std_floor: config.std_floor,
        })
    }

    /// The raw input rows `[s(t), next-state columns]`.
    fn assemble(kind: ImKind, layout: &Layout, states: &[f32], next: &[f32]) -> Result<Vec<f32>> {
        let sd = layout.state_dim();
        let cols = next_columns(kind, layout)?;
        let n = states.len() / sd;
        let mut x = Vec::with_capacity(n * (sd + cols.len()));
        for r in 0..n {
            x.extend_from_slice(&states[r * sd..(r + 1) * sd]);
            x.extend(cols.iter().map(|&c| next[r * sd + c]));
        }
        Ok(x)
    }

    /// Which network this is.
    pub fn kind(&self) -> ImKind {
        self.spec.kind
    }

    /// The architecture.
    pub fn config(&self) -> &ImConfig {
        &self.spec.config
    }

    /// The output groups: the action groups, or the `joints` group for the pre-network.
    pub fn output_groups(&self) -> Vec<Group> {
        match self.kind() {
            ImKind::PreNetwork => vec![joints(&self.layout).expect("checked at training").0.clone()],
            _ => self.layout.action.clone(),
        }
    }

    /// Predicts from rows of `s(t)` and `s(t+1)` (both `n x state_dim`): `a(t)`, or `theta(t+1)` for
    /// the pre-network. The `joints` columns of `next_states` are ignored except by the base IM.
    pub fn predict(&self, states: &Matrix, next_states: &Matrix) -> Result<Matrix> {
        let sd = self.layout.state_dim();
        check_matrix("states", states, sd)?;
        check_matrix("next states", next_states, sd)?;
        if states.rows() != next_states.rows() {
            return Err(ModelError::Shape {
                what: "next-state rows".into(),
                expected: states.rows(),
                got: next_states.rows(),
            });
        }
        let x = Self::assemble(self.kind(), &self.layout, states.as_slice(), next_states.as_slice())?;
        Ok(Matrix::new(states.rows(), self.reg.outputs(), self.reg.predict(&x))?)
    }

    /// The model as a differentiable function of `[batch, state]` tensors `s(t)` and `s(t+1)` on
    /// `device` (its weights frozen), reading the columns of `s(t+1)` that [`InverseModel::predict`]
    /// reads (for L_TM^(II)).
    pub(crate) fn frozen(&self, device: &Device) -> Result<FrozenRegressor> {
        Ok(FrozenRegressor::new(&self.reg, Some(next_columns(self.kind(), &self.layout)?), device))
    }

    /// The base IM's actions with `theta(t+1)` taken from `theta` instead of `next_states`.
    pub fn predict_with(&self, states: &Matrix, next_states: &Matrix, theta: ThetaSource<'_>) -> Result<Matrix> {
        if self.kind() != ImKind::Base {
            return Err(crate::error::invalid("theta source", "only the base IM reads theta(t+1)"));
        }
        let joints = joints_range(&self.layout)?;
        let sd = self.layout.state_dim();
        let mut next = next_states.as_slice().to_vec();
        let n = next_states.rows();
        match theta {
            ThetaSource::True => {}
            ThetaSource::Zero => {
                for r in 0..n {
                    next[r * sd + joints.start..r * sd + joints.end].fill(0.0);
                }
            }
            ThetaSource::Sampled { pool, seed } => {
                check_layout(&self.layout, &pool.layout)?;
                if pool.is_empty() {
                    return Err(ModelError::Empty("no transitions to sample theta(t+1) from".into()));
                }
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                for r in 0..n {
                    for c in joints.clone() {
                        next[r * sd + c] = pool.next_states.row(rng.random_range(0..pool.len()))[c];
                    }
                }
            }
            ThetaSource::PreNetwork(pre) => {
                if pre.kind() != ImKind::PreNetwork {
                    return Err(crate::error::invalid("theta source", "the model given as pre-network is not one"));
                }
                check_layout(&self.layout, &pre.layout)?;
                let theta = pre.predict(states, next_states)?;
                for r in 0..n {
                    next[r * sd + joints.start..r * sd + joints.end].copy_from_slice(theta.row(r));
                }
            }
        }
        self.predict(states, &Matrix::new(n, sd, next)?)
    }

    /// Errors on `data`, per output group (the pre-network: of `theta(t+1)`; otherwise of `a(t)`).
    pub fn evaluate(&self, data: &Transitions) -> Result<Metrics> {
        self.evaluate_inner(data, None)
    }

    /// The base IM's errors on `data` with `theta(t+1)` from `theta`.
    pub fn evaluate_with(&self, data: &Transitions, theta: ThetaSource<'_>) -> Result<Metrics> {
        self.evaluate_inner(data, Some(theta))
    }

    fn evaluate_inner(&self, data: &Transitions, theta: Option<ThetaSource<'_>>) -> Result<Metrics> {
        self.check_data(data)?;
        let pred = match theta {
            None => self.predict(&data.states, &data.next_states)?,
            Some(t) => self.predict_with(&data.states, &data.next_states, t)?,
        };
        let target = match self.kind() {
            ImKind::PreNetwork => data.next_states.columns(joints_range(&self.layout)?),
            _ => data.actions.clone(),
        };
        Ok(self.score(&self.output_groups(), &pred, &target))
    }
}

/// The pre-computation assembly (Fig. 4.3): the pre-network predicts `theta(t+1)` from
/// `[s(t), s'(t+1)]`, and the base IM reads `[s(t), theta(t+1), s'(t+1)]` (the full next state).
#[derive(Debug, Clone)]
pub struct ImAssembly {
    /// `[s(t), s'(t+1)] -> theta(t+1)`.
    pub pre_network: InverseModel,
    /// `[s(t), s(t+1)] -> a(t)`.
    pub base: InverseModel,
}

impl ImAssembly {
    /// Puts a trained pre-network in front of a trained base IM, checking kinds and layouts.
    pub fn new(pre_network: InverseModel, base: InverseModel) -> Result<Self> {
        if pre_network.kind() != ImKind::PreNetwork || base.kind() != ImKind::Base {
            return Err(crate::error::invalid("assembly", "needs a pre-network and a base IM"));
        }
        check_layout(&base.layout, &pre_network.layout)?;
        Ok(ImAssembly { pre_network, base })
    }

    /// `a(t)` from `s(t)` and `s'(t+1)` (the `joints` columns of `next_states` are ignored).
    pub fn predict(&self, states: &Matrix, next_states: &Matrix) -> Result<Matrix> {
        self.base.predict_with(states, next_states, ThetaSource::PreNetwork(&self.pre_network))
    }

    /// The assembly's action errors on `data`.
    pub fn evaluate(&self, data: &Transitions) -> Result<Metrics> {
        self.base.evaluate_with(data, ThetaSource::PreNetwork(&self.pre_network))
    }
}
