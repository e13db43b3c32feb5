//! Unit tests of the aided loss on plans injected directly (not produced by a TM): with an
//! exact FM and IM of a linear world, what L_TM^(II) measures, when it equals L_TM^(I), and
//! where its gradients go.
//!
//! The world: joints `theta` (2) and an effector `ef = A theta + c` (2), `theta(t+1) =
//! theta(t) + a(t)`. With `A` invertible the monolithic IM `a = A^-1 (ef(t+1) - ef(t))` is exact,
//! and linear networks learn both models to f32 rounding. Then Alg. 4.2's rectified state is
//! `s~(t) = [theta(0) + A^-1 (ef^(t) - ef(0)), ef^(t)]`: the state the plan's effector implies.
//! So L_TM^(II) = L_TM^(I) exactly when the plan's effector (what the IM reads) is right at every
//! step and its goal step is right: its joint errors are then measured against the truth, as
//! L_TM^(I) measures them. An effector error is not (the rectified state follows it).

use super::aided::{Aid, AidedTm};
use super::net::{TmNet, TmShape};
use super::{Prepared, TrajectorySet};
use crate::config::{Activation, AidedConfig, FmConfig, ImConfig, RecurrentCell, TmConfig, TrainConfig};
use crate::im::{ImKind, ImSpec};
use crate::model::Model;
use crate::regressor::{DenseSpec, Regressor, RegressorMeta};
use crate::trainer::Batcher;
use crate::{ForwardModel, InverseModel, TrajectoryModel, default_device};
use burn::module::Module;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::{Matrix, NormStats, Trajectory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

// The linear world of the integration tests.
#[path = "../../tests/common/mod.rs"]
mod common;
use common::{A, C, layout};

const L: usize = 6;

fn state(th: [f32; 2]) -> [f32; 4] {
    [th[0], th[1], A[0][0] * th[0] + A[0][1] * th[1] + C[0], A[1][0] * th[0] + A[1][1] * th[1] + C[1]]
}

/// Straight lines of 4 steps (padded to `L`) between random joint configurations.
fn lines(n: usize, rng: &mut ChaCha8Rng) -> TrajectorySet {
    let trajectories: Vec<Trajectory> = (0..n)
        .map(|e| {
            let (a, b) = ([rng.random_range(-1.0..1.0f32), 0.3], [rng.random_range(-1.0..1.0f32), -0.4]);
            let states: Vec<f32> = (0..=4)
                .flat_map(|t| {
                    let f = t as f32 / 4.0;
                    state([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])])
                })
                .collect();
            Trajectory {
                episode: e as u64,
                states: Matrix::new(5, 4, states).unwrap(),
                actions: Matrix::new(0, 2, vec![]).unwrap(),
            }
        })
        .collect();
    TrajectorySet::from_trajectories(&layout(), &trajectories, L).unwrap()
}

/// A one-layer linear network of `inputs -> heads` with input-major weights `w` (one matrix per
/// head), no normalisation (mean 0, std 1), and an identity skip where `skip` says.
fn linear_regressor(
    inputs: &[&str],
    outputs: &[&str],
    heads: &[(usize, Vec<f32>)],
    skip: Vec<Option<usize>>,
) -> Regressor {
    let device = default_device();
    let stats = |cols: &[&str]| NormStats {
        columns: cols.iter().map(|c| c.to_string()).collect(),
        mean: vec![0.0; cols.len()],
        std: vec![1.0; cols.len()],
        count: 1,
    };
    let meta = RegressorMeta {
        input_norm: stats(inputs),
        target_norm: stats(outputs),
        head_sizes: heads.iter().map(|h| h.0).collect(),
        periodic: vec![false; outputs.len()],
        skip,
    };
    let network =
        DenseSpec { trunk: vec![], head_hidden: vec![], activation: Activation::Identity, linear_skip: false };
    let mut net = network.shape(&meta).zeros(&device);
    for (head, (out, w)) in net.heads.iter_mut().zip(heads) {
        head.layers[0] = Linear {
            weight: Param::from_data(TensorData::new(w.clone(), [inputs.len(), *out]), &device),
            bias: Some(Param::from_data(TensorData::new(vec![0.0f32; *out], [*out]), &device)),
        };
    }
    Regressor::from_parts(meta, network, net, device)
}

/// The world's FM and monolithic IM, built with their exact weights.
fn exact_models() -> (ForwardModel, InverseModel) {
    let s = ["theta_0", "theta_1", "ef_x", "ef_y"];
    // FM: joints change by a; the effector by A a (input-major: row = input, column = output).
    let mut joints = vec![0.0f32; 12];
    let mut effector = vec![0.0f32; 12];
    for k in 0..2 {
        joints[(4 + k) * 2 + k] = 1.0;
        for i in 0..2 {
            effector[(4 + k) * 2 + i] = A[i][k];
        }
    }
    let fm_reg = linear_regressor(
        &["theta_0", "theta_1", "ef_x", "ef_y", "a_0", "a_1"],
        &s,
        &[(2, joints), (2, effector)],
        (0..4).map(Some).collect(),
    );
    // IM: a = A^-1 (ef(t+1) - ef(t)).
    let det = A[0][0] * A[1][1] - A[0][1] * A[1][0];
    let inv = [[A[1][1] / det, -A[0][1] / det], [-A[1][0] / det, A[0][0] / det]];
    let mut w = vec![0.0f32; 12];
    for o in 0..2 {
        for j in 0..2 {
            w[(2 + j) * 2 + o] = -inv[o][j];
            w[(4 + j) * 2 + o] = inv[o][j];
        }
    }
    let im_reg = linear_regressor(
        &["theta_0", "theta_1", "ef_x", "ef_y", "ef_x_next", "ef_y_next"],
        &["a_0", "a_1"],
        &[(2, w)],
        vec![None; 2],
    );
    let fm = Model { spec: FmConfig::default(), layout: layout(), train: None, reg: fm_reg };
    let im = Model {
        spec: ImSpec { kind: ImKind::Monolithic, config: ImConfig::default() },
        layout: layout(),
        train: None,
        reg: im_reg,
    };
    (fm, im)
}

fn tensor3(v: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// The world, its exact models, straight lines and what the loss needs, on the plain device.
struct Fixture {
    fm: ForwardModel,
    im: InverseModel,
    data: TrajectorySet,
    aid: Aid,
    device: Device,
}

fn fixture() -> Fixture {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (fm, im) = exact_models();
    let data = lines(16, &mut rng);
    let config = TmConfig { steps: L, ..TmConfig::default() };
    let meta = Prepared::new(&data, &config).unwrap().meta;
    let device = default_device();
    let aid = TrajectoryModel::aid(&meta, &layout(), &config, &fm, &im, &device).unwrap();
    Fixture { fm, im, data, aid, device }
}

impl Fixture {
    fn starts(&self) -> Tensor<2> {
        Tensor::from_data(TensorData::new(self.data.start_values().to_vec(), [self.data.len(), 4]), &self.device)
    }

    fn goals(&self) -> Tensor<2> {
        Tensor::from_data(TensorData::new(self.data.goal_values().to_vec(), [self.data.len(), 4]), &self.device)
    }

    fn truth(&self) -> Vec<f32> {
        self.data.padded_values().to_vec()
    }

    fn plan(&self, v: Vec<f32>) -> Tensor<3> {
        tensor3(v, [self.data.len(), L, 4], &self.device)
    }

    /// L_TM^(I) of a plan (physical): the mean over heads of the MSE of `(plan - truth) / std`
    /// over episodes, steps and columns (the standardised-target error with `predict_delta`).
    fn loss_i(&self, plan: &[f32]) -> f64 {
        let std = values(self.aid.target_std.clone());
        let mut heads = [0.0f64; 2];
        for (k, (p, t)) in plan.iter().zip(self.truth()).enumerate() {
            let c = k % 4;
            heads[c / 2] += ((p - t) as f64 / std[c] as f64).powi(2);
        }
        let per_head = (plan.len() / 2) as f64;
        (heads[0] + heads[1]) / per_head / 2.0
    }

    fn loss_ii(&self, plan: &[f32]) -> f64 {
        values(self.aid.loss(self.plan(plan.to_vec()), self.starts(), self.goals(), None))[0] as f64
    }

    fn rectified(&self, plan: &[f32]) -> Vec<f32> {
        self.rectified_with(plan, None)
    }

    fn rectified_with(&self, plan: &[f32], anchor_every: Option<usize>) -> Vec<f32> {
        values(self.aid.rectify(&self.plan(plan.to_vec()), self.starts(), anchor_every))
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// `truth` with `delta` added to column `col` of every step but the last.
fn perturbed(truth: &[f32], cols: &[usize], rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut p = truth.to_vec();
    for (k, v) in p.iter_mut().enumerate() {
        let (step, col) = ((k / 4) % L, k % 4);
        if step + 1 < L && cols.contains(&col) {
            *v += rng.random_range(-0.2..0.2f32);
        }
    }
    p
}

#[test]
fn the_frozen_models_compute_what_predict_computes() {
    let f = fixture();
    let t = common::transitions(2, 32, 3);
    let fm = f.fm.frozen(&f.device);
    let tensor =
        |m: &Matrix| Tensor::<2>::from_data(TensorData::new(m.as_slice().to_vec(), [m.rows(), m.cols()]), &f.device);
    let ours = values(fm.forward(tensor(&t.states), tensor(&t.actions)));
    assert!(max_diff(&ours, &f.fm.predict(&t.states, &t.actions).unwrap().into_vec()) < 1e-5);
    let im = f.im.frozen(&f.device).unwrap();
    let ours = values(im.forward(tensor(&t.states), tensor(&t.next_states)));
    assert!(max_diff(&ours, &f.im.predict(&t.states, &t.next_states).unwrap().into_vec()) < 1e-5);
    // The models are exact on this world (to f32 rounding).
    assert!(f.fm.evaluate(&t).unwrap().mae("effector_position") < 1e-6);
    assert!(f.im.evaluate(&t).unwrap().mae("joints") < 1e-5, "{:?}", f.im.evaluate(&t).unwrap());
}

#[test]
fn with_exact_models_the_aided_loss_is_the_plain_loss_where_the_plan_is_reachable() {
    let f = fixture();
    let truth = f.truth();
    let mut rng = ChaCha8Rng::seed_from_u64(5);

    // The true trajectory: rectified into itself, both losses ~0.
    assert!(max_diff(&f.rectified(&truth), &truth) < 2e-4, "{}", max_diff(&f.rectified(&truth), &truth));
    assert!(f.loss_i(&truth) == 0.0 && f.loss_ii(&truth) < 1e-6, "{}", f.loss_ii(&truth));

    // Joint errors only (the IM does not read the plan's joints): the rectified trajectory is the
    // truth, and L_TM^(II) is L_TM^(I).
    let joints = perturbed(&truth, &[0, 1], &mut rng);
    assert!(max_diff(&f.rectified(&joints), &truth) < 2e-4);
    let (l1, l2) = (f.loss_i(&joints), f.loss_ii(&joints));
    assert!(l1 > 0.01, "{l1}");
    assert!((l2 - l1).abs() < 1e-3 * l1, "L_I {l1}, L_II {l2}");

    // Effector errors: the rectified states follow the plan's effector, so L_TM^(II) is not
    // L_TM^(I) (the test can fail).
    let effector = perturbed(&truth, &[2, 3], &mut rng);
    let (l1, l2) = (f.loss_i(&effector), f.loss_ii(&effector));
    assert!((l2 - l1).abs() > 0.1 * l1, "L_I {l1}, L_II {l2}");
    assert!(max_diff(&f.rectified(&effector), &truth) > 0.01);
}

#[test]
fn aided_gradients_reach_the_tm_and_not_the_frozen_models() {
    let f = fixture();
    let train = TrainConfig { epochs: 1, batch_size: 8, ..TrainConfig::default() };
    let config = TmConfig { cell: RecurrentCell::Gru, units: 8, head: vec![4], steps: L, ..TmConfig::default() };
    let prepared = Prepared::new(&f.data, &config).unwrap();
    let mut trainer = crate::trainer::Trainer::new(&train, &f.device, &|_, _| {}).unwrap();
    let ad = trainer.device().clone();
    let tm: TmNet = TmShape::new(&config).init(8, &prepared.meta.head_sizes, trainer.rng(), &ad).unwrap();
    let aid = TrajectoryModel::aid(&prepared.meta, &layout(), &config, &f.fm, &f.im, &ad).unwrap();
    let model = AidedTm { tm, aid: Arc::new(aid), scheme: AidedConfig::as_written() };
    let batch = prepared.samples.batch(&[0, 1, 2, 3], &ad);
    let grads = model.aided_loss(batch).backward();
    let gru = &model.tm.gru.as_ref().unwrap().layers[0];
    let g = values(gru.weight_ih.grad(&grads).expect("the recurrent stack gets a gradient"));
    assert!(g.iter().any(|&v| v != 0.0));
    assert!(model.tm.dense.heads[0].layers[1].weight.grad(&grads).is_some());
    assert!(model.aid.fm.net.heads[1].layers[0].weight.grad(&grads).is_none());
    assert!(model.aid.im.net.heads[0].layers[0].weight.grad(&grads).is_none());
    // Trained, only the TM moves: the frozen models' weights are the FM's and IM's.
    assert_eq!(crate::net::flat_weights(&model.aid.fm.net.valid()), f.fm.flat_weights());
}

#[test]
fn anchoring_restarts_the_rectified_chain_on_the_plan() {
    let f = fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let plan = perturbed(&f.truth(), &[2, 3], &mut rng);
    let n = f.data.len();
    // The reference: the rectified state of step t from `from(t)` (s(0) or the plan's s^(t-1)).
    let step = |t: usize, from: &[f32]| -> Vec<f32> {
        let planned: Vec<f32> = (0..n).flat_map(|i| plan[(i * L + t) * 4..(i * L + t + 1) * 4].to_vec()).collect();
        let (from, planned) = (Matrix::new(n, 4, from.to_vec()).unwrap(), Matrix::new(n, 4, planned).unwrap());
        let action = f.im.predict(&from, &planned).unwrap();
        f.fm.predict(&from, &action).unwrap().into_vec()
    };
    let plan_row =
        |t: usize| (0..n).flat_map(|i| plan[(i * L + t) * 4..(i * L + t + 1) * 4].to_vec()).collect::<Vec<f32>>();
    let at = |v: &[f32], t: usize| {
        (0..n).flat_map(|i| v[(i * L + t) * 4..(i * L + t + 1) * 4].to_vec()).collect::<Vec<f32>>()
    };
    let starts = f.data.start_values().to_vec();
    for k in [1, 2] {
        let anchored = f.rectified_with(&plan, Some(k));
        let mut prev = starts.clone();
        for t in 0..L {
            if t > 0 && t % k == 0 {
                prev = plan_row(t - 1);
            }
            let want = step(t, &prev);
            assert!(max_diff(&at(&anchored, t), &want) < 1e-4, "k {k}, step {}", t + 1);
            prev = want;
        }
    }
    // Anchoring never within L is the chain as written; at every step it is not (the test can fail).
    let chain = f.rectified(&plan);
    assert_eq!(f.rectified_with(&plan, Some(L)), chain);
    assert!(max_diff(&f.rectified_with(&plan, Some(1)), &chain) > 0.01);
}

#[test]
fn the_elementwise_weight_adds_the_plain_loss() {
    let f = fixture();
    let config = TmConfig { cell: RecurrentCell::Gru, units: 8, head: vec![4], steps: L, ..TmConfig::default() };
    let prepared = Prepared::new(&f.data, &config).unwrap();
    let tm: TmNet =
        TmShape::new(&config).init(8, &prepared.meta.head_sizes, &mut ChaCha8Rng::seed_from_u64(3), &f.device).unwrap();
    let aid = Arc::new(TrajectoryModel::aid(&prepared.meta, &layout(), &config, &f.fm, &f.im, &f.device).unwrap());
    let batch = || prepared.samples.batch(&[0, 1, 2, 3, 4], &f.device);
    let scheme = |anchor_every, elementwise_weight| AidedTm {
        tm: tm.clone(),
        aid: aid.clone(),
        scheme: AidedConfig { anchor_every, elementwise_weight },
    };
    let loss = |m: AidedTm| values(m.aided_loss(batch()))[0] as f64;
    let plain = values(crate::trainer::Objective::loss(&tm, batch()))[0] as f64;
    for anchor in [None, Some(1)] {
        let (alone, with) = (loss(scheme(anchor, 0.0)), loss(scheme(anchor, 2.5)));
        assert!(plain > 0.01 && alone > 0.01, "{plain} {alone}");
        assert!((with - (alone + 2.5 * plain)).abs() < 1e-5 * with, "{anchor:?}: {with} vs {alone} + 2.5 x {plain}");
    }
    assert!((loss(scheme(None, 0.0)) - loss(scheme(Some(1), 0.0))).abs() > 1e-4);
}
