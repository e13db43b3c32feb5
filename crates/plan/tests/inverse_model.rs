//! A trained inverse model as the action model: batched actions of the layout's width, the
//! pre-network refused, bad rows named; and one executed closed loop on a recorded plan.

use causarm_datagen::{PickAndPlace, Routine, run_episode};
use causarm_dataset::{Matrix, Transitions};
use causarm_models::{ImConfig, ImKind, InverseModel, TrainConfig, default_device};
use causarm_plan::*;
use causarm_sim::Scene;

/// An inverse model of `kind` trained for one epoch on episode 1's own transitions.
fn quick_im(kind: ImKind) -> (InverseModel, Vec<f64>, Scene) {
    let routine = PickAndPlace::default();
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let rec = run_episode(&routine, &mut scene, 1, 0).unwrap();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let n = rec.episode.actions.len() / ad;
    let m = |v: &[f64], cols| Matrix::new(n, cols, v.iter().map(|&x| x as f32).collect()).unwrap();
    let data = Transitions {
        layout: layout.clone(),
        states: m(&rec.episode.states[..n * sd], sd),
        actions: m(&rec.episode.actions, ad),
        next_states: m(&rec.episode.states[sd..], sd),
        episode: vec![1; n],
        step: (0..n as u32).collect(),
    };
    let config = ImConfig { hidden: vec![16], ..ImConfig::default() };
    let train = TrainConfig { epochs: 1, batch_size: 16, ..TrainConfig::default() };
    let (im, _) = InverseModel::train(kind, &data, &config, &train, &default_device(), &|_, _| {}).unwrap();
    (im, rec.episode.states, scene)
}

#[test]
fn an_inverse_model_gives_batched_actions_and_runs_a_plan() {
    let (im, states, mut scene) = quick_im(ImKind::Monolithic);
    let layout = im.layout().clone();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let n = states.len() / sd - 1;
    let actions = im.actions(&states[..n * sd], &states[sd..]).unwrap();
    assert_eq!(actions.len(), n * ad);
    assert!(actions.iter().all(|a| a.is_finite()));
    // Row by row gives the same as the batch (to f32 rounding of the batched kernels).
    let row = im.actions(&states[3 * sd..4 * sd], &states[4 * sd..5 * sd]).unwrap();
    for (a, b) in row.iter().zip(&actions[3 * ad..4 * ad]) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }

    let mut bad = states[..2 * sd].to_vec();
    bad[sd + 2] = f64::INFINITY;
    let e = im.actions(&bad, &states[sd..3 * sd]).unwrap_err();
    assert_eq!(e.to_string(), "states: row 1, column `obj1_z` is inf, not finite");
    let e = im.actions(&states[..sd], &states[sd..3 * sd]).unwrap_err();
    assert!(matches!(e, PlanError::Length { got: 2, .. }), "{e}");

    // The IM's padding tail is a number; an executed plan is an outcome, whatever the IM's skill.
    let plan = Plan::new(&layout, states[sd..].to_vec()).unwrap();
    let tail = padding_tail(&im, &plan, n - 3).unwrap();
    assert_eq!(tail.steps, 3);
    assert!(tail.mean_norm.unwrap() > 0.0 && tail.max_norm.unwrap().is_finite());
    let planner = RecordedPlanner::new(layout.clone(), states).unwrap();
    let config = ExecConfig { mapping: CommandMapping::Scaled { gain: 2.0 }, ..ExecConfig::default() };
    let exec = Executor::new(layout, config).unwrap();
    let out = exec.execute(&mut scene, Start::episode(0, 1), planner.goal(), &planner, &im).unwrap();
    assert_eq!(out.steps, n);
    assert!(out.step_errors.iter().all(|e| e.effector_m.is_finite()));
}

#[test]
fn a_pre_network_is_no_action_model() {
    let (pre, states, _) = quick_im(ImKind::PreNetwork);
    let sd = pre.layout().state_dim();
    let e = pre.actions(&states[..sd], &states[sd..2 * sd]).unwrap_err();
    assert!(matches!(e, PlanError::ImKind("pre-network")), "{e}");
}
