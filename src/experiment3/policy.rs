//! Beyond the thesis, what a robot would run: the servo-command model (the executor's default
//! mapping from a wanted joint change to servo targets, with no look-ahead in the simulator) and
//! the goal-conditioned policy `a(t) = pi(s(t), g)` (behaviour cloning of the routine), both
//! fitted on the trajectory models' training episodes only. Fresh goals, from no recorded
//! episode, test the policy on what it never saw.

use super::planning::recorded_states;
use super::stages::Context;
use super::tm::{TmData, episode_transitions};
use crate::pipeline::{Job, Task, cached_json, counter};
use anyhow::{Context as _, Result};
use causarm_dataset::{Dataset, Matrix};
use causarm_layout::seed::{SeedStream, derive_seed};
use causarm_models::{Policy, PolicyData, TrainReport};
use causarm_plan::{CommandEpisode, CommandModel, GOAL_FEATURES, Goal, goal_features};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::time::Instant;

/// The first episode index of the fresh goals' starts: far beyond any run's recorded episodes,
/// so a fresh start is never a recorded one.
pub const FRESH_FIRST_INDEX: u64 = 1 << 40;

/// The seed of fresh goal `k`'s draw in a run seeded `run_seed`.
pub(super) fn fresh_goal_seed(run_seed: u64, k: u64) -> u64 {
    derive_seed(run_seed, SeedStream::FreshGoal, k)
}

/// The servo-command model of the training episodes (`models/jobs/command_model.json`).
pub(super) fn command_model(cx: &Context, data: &TmData) -> Result<CommandModel> {
    cached_json(&cx.run.jobs()?.join("command_model.json"), || {
        let dataset = Dataset::open(cx.run.data()).context("opening the experiment's data")?;
        let train: HashSet<u64> = data.train.episodes().iter().copied().collect();
        let mut episodes = Vec::new();
        for e in dataset.episodes() {
            let e = e?;
            if train.contains(&e.id) {
                episodes.push(e);
            }
        }
        let model = CommandModel::fit(
            dataset.layout(),
            episodes.iter().map(|e| CommandEpisode { states: &e.states, actions: &e.actions, commands: &e.commands }),
        )
        .context("fitting the servo-command model on the training episodes")?;
        let fit = model.fit_report();
        tracing::info!(steps = fit.steps, mae_rad = fit.mae_rad, delta_mae_rad = fit.delta_mae_rad, "command model");
        Ok(model)
    })
}

/// The policy's training record (`models/jobs/policy.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct PolicyRecord {
    /// Training rows (transitions of the training episodes).
    pub(super) rows: usize,
    pub(super) report: TrainReport,
    pub(super) wall_s: f64,
}

/// The goal-conditioned policy of the training episodes (a [`Job`] of its own: `policy.ckpt`).
pub(super) fn policy(cx: &Context, data: &TmData) -> Result<(Policy, PolicyRecord)> {
    let p = &cx.config.models.policy;
    let (layout, device) = (&cx.data.layout, cx.device);
    let tick = counter((cx.progress)(&Task::new("policy", p.train.epochs as u64, "epochs")));
    let job = Job::new(&cx.run.jobs()?, "policy");
    if job.is_done() {
        (0..p.train.epochs).for_each(|_| tick());
    }
    job.run(
        |path| Policy::load_for(path, layout, device),
        || {
            let t = Instant::now();
            let (states, goals, actions) = policy_rows(cx, data)?;
            let cols: Vec<String> = GOAL_FEATURES.iter().map(|&c| c.to_owned()).collect();
            let rows = states.rows();
            let train = PolicyData { layout, states: &states, goals: &goals, goal_columns: &cols, actions: &actions };
            let (policy, report) = Policy::train(train, &p.net, &p.train, device, &|_, _| tick())?;
            Ok((policy, PolicyRecord { rows, report, wall_s: t.elapsed().as_secs_f64() }))
        },
        |policy, path| Ok(policy.save(path)?),
    )
}

/// Every transition of the training episodes with the goal features of its episode's goal
/// (the recorded `s(T)` made a partial goal, resolved in `s(t)`).
fn policy_rows(cx: &Context, data: &TmData) -> Result<(Matrix, Matrix, Matrix)> {
    let layout = &cx.data.layout;
    let sd = layout.state_dim();
    let size = cx.config.routine.scene.cube_size_m;
    let mut goal_of = HashMap::new();
    for (i, &id) in data.train.episodes().iter().enumerate() {
        let states = recorded_states(&data.train, i);
        let goal = Goal::from_states(layout, &states[..sd], &states[states.len() - sd..], size)
            .with_context(|| format!("the goal of training episode {id}"))?;
        goal_of.insert(id, goal);
    }
    let train = episode_transitions(cx.data, data.train.episodes());
    let mut goals = Vec::with_capacity(train.len() * GOAL_FEATURES.len());
    for r in 0..train.len() {
        let s: Vec<f64> = train.states.row(r).iter().map(|&x| f64::from(x)).collect();
        let resolved = goal_of[&train.episode[r]].resolve(layout, &s, size)?;
        goals.extend(goal_features(layout, &s, &resolved)?.into_iter().map(|x| x as f32));
    }
    let goals = Matrix::new(train.len(), GOAL_FEATURES.len(), goals)?;
    Ok((train.states, goals, train.actions))
}
