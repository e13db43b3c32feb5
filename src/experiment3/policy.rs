//! Beyond the thesis, what a robot would run: the servo-command model (the executor's default
//! mapping from a wanted joint change to servo targets, with no look-ahead in the simulator) and
//! the goal-conditioned policy `a(t) = pi(s(t), g)` (behaviour cloning of the routine), both
//! fitted on the trajectory models' training episodes only. Fresh goals, from no recorded
//! episode, test the policy on what it never saw.

use super::config::Context;
use super::tm::TmData;
use crate::jobs::{Cost, Graph};
use crate::pipeline::{Job, Task, cached_job, counter};
use anyhow::{Context as _, Result, ensure};
use causarm_datagen::PlacementExpert;
use causarm_dataset::{Dataset, Matrix};
use causarm_layout::Layout;
use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS, MAGNET, OBJECT1_POSITION, OBJECT2_POSITION};
use causarm_layout::seed::{SeedStream, derive_seed};
use causarm_models::{Policy, PolicyData, PolicyOutput, TrainConfig, TrainReport, cpu_threads, run_jobs};
use causarm_plan::{
    CommandEpisode, CommandMapping, CommandModel, ExecConfig, Executor, GOAL_FEATURES, Goal, GoalPolicy, Labelled,
    Mode, ResolvedGoal, Start, goal_features,
};
use causarm_sim::{MagnetSwitch, Scene};
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::collections::HashSet;
use std::path::Path;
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
    cached_job(cx.scope, COMMANDS_JOB, &cx.run.jobs()?.join("command_model.json"), || {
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

/// The policy's training record (`models/jobs/policy.json`, and `policy-r<k>.json` for the
/// DAgger rounds before it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct PolicyRecord {
    /// Training rows: the demonstrations' transitions and every earlier round's labels.
    pub(super) rows: usize,
    pub(super) report: TrainReport,
    pub(super) wall_s: f64,
    /// The rollouts that labelled this round's new rows (none for behaviour cloning).
    #[serde(default)]
    pub(super) rounds: Vec<DaggerRound>,
}

impl PolicyRecord {
    /// Seconds spent making the policy: every round's training and rollouts.
    pub(super) fn total_wall_s(&self) -> f64 {
        self.wall_s + self.rounds.iter().map(|r| r.train_wall_s + r.wall_s).sum::<f64>()
    }
}

/// One DAgger round's rollouts: the last policy run from every training episode's start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct DaggerRound {
    /// Training time of the policy rolled out (s).
    pub(super) train_wall_s: f64,
    /// Time of the rollouts and their labelling (s).
    pub(super) wall_s: f64,
    /// Rollouts (training episodes).
    pub(super) rollouts: usize,
    /// Those that placed their cube.
    pub(super) successes: usize,
    /// Those that never lifted their cube (1 cm above its start).
    pub(super) never_lifted: usize,
    /// Those that lifted it but did not release it within the budget.
    pub(super) not_released: usize,
    /// States labelled by the routine.
    pub(super) labelled: usize,
    /// States left out: there the routine would command a larger joint offset than any in its
    /// own training episodes.
    pub(super) unlabelled: usize,
}

/// Rows a policy learns from: `s(t)`, the goal's features and the target row.
struct Rows {
    states: Vec<f32>,
    goals: Vec<f32>,
    targets: Vec<f32>,
    /// The largest joint entry of the demonstrations' targets (rad).
    largest_joint_label: f64,
}

impl Rows {
    fn len(&self, state_dim: usize) -> usize {
        self.states.len() / state_dim
    }

    fn push(&mut self, layout: &Layout, state: &[f64], goal: &ResolvedGoal, target: &[f64]) -> Result<()> {
        self.states.extend(state.iter().map(|&x| x as f32));
        self.goals.extend(goal_features(layout, state, goal)?.into_iter().map(|x| x as f32));
        self.targets.extend(target.iter().map(|&x| x as f32));
        Ok(())
    }
}

/// A training episode: where it starts and the goal its routine reached (one a run may be
/// asked for: a cube knocked off the cube area is the goal of no run).
struct Demo {
    id: u64,
    goal: Goal,
}

/// The goal-conditioned policy of the training episodes: behaviour cloning, then
/// `policy.dagger_rounds` DAgger rounds, each a [`Job`] of its own (`policy-r<k>.ckpt`; the
/// last is `policy.ckpt`), so that an interrupted run resumes at its last finished round.
pub(super) fn policy(cx: &Context, data: &TmData) -> Result<(Policy, PolicyRecord)> {
    let p = &cx.config.models.policy;
    let (layout, device) = (&cx.data.layout, cx.device);
    let rounds = p.dagger_rounds;
    let load = |path: &std::path::Path| Policy::load_for(path, layout, device);
    let last = Job::new(&cx.run.jobs()?, &policy_job(rounds, rounds));
    if last.is_done() {
        // Done before: no round needs its demonstrations or rollouts again.
        cx.scope.compute(&last.name, true)?;
        return last.run(load, || unreachable!("the job is done"), |_, _| unreachable!("the job is done"));
    }
    let total = (rounds as u64 + 1) * p.train.epochs as u64;
    let tick = counter((cx.progress)(&Task::new("policy", total, "epochs")));
    let (demos, mut rows) = demonstrations(cx, data)?;
    let demo_rows = rows.len(layout.state_dim());
    let mut history = Vec::new();
    for round in 0..=rounds {
        let job = Job::new(&cx.run.jobs()?, &policy_job(round, rounds));
        cx.scope.compute(&job.name, job.is_done())?;
        // Every round takes as many optimiser steps as behaviour cloning did.
        let n = rows.len(layout.state_dim());
        let epochs = (p.train.epochs * demo_rows).div_ceil(n.max(1)).max(1);
        let train_config = TrainConfig { epochs, ..p.train.clone() };
        // The bar counts behaviour-cloning epochs: a round's epochs fill the same share.
        let base = p.train.epochs;
        let done = Cell::new(0usize);
        let tick_round = || {
            let i = done.get();
            done.set(i + 1);
            ((i * base / epochs)..((i + 1) * base / epochs)).for_each(|_| tick());
        };
        if job.is_done() {
            (0..base).for_each(|_| tick());
        }
        let trained = !job.is_done();
        let (policy, record) = job.run(
            load,
            || {
                let t = Instant::now();
                let m = |v: &[f32], w: usize| Matrix::new(n, w, v.to_vec());
                let (states, goals) = (m(&rows.states, layout.state_dim())?, m(&rows.goals, GOAL_FEATURES.len())?);
                let targets = m(&rows.targets, p.output.columns(layout)?.len())?;
                let cols: Vec<String> = GOAL_FEATURES.iter().map(|&c| c.to_owned()).collect();
                let train = PolicyData {
                    layout,
                    states: &states,
                    goals: &goals,
                    goal_columns: &cols,
                    output: p.output,
                    actions: &targets,
                };
                let (policy, report) = Policy::train(train, &p.net, &train_config, device, &|_, _| tick_round())?;
                let wall_s = t.elapsed().as_secs_f64();
                Ok((policy, PolicyRecord { rows: n, report, wall_s, rounds: history.clone() }))
            },
            |policy, path| Ok(policy.save(path)?),
        )?;
        if trained {
            cx.scope.finished([job.name.as_str()])?;
        }
        if round == rounds {
            return Ok((policy, record));
        }
        drop(policy);
        history = record.rounds.clone();
        let mut rolled = dagger_round(cx, data, &job.checkpoint, &demos, &mut rows)?;
        rolled.train_wall_s = record.wall_s;
        history.push(rolled);
        let last = history.last().expect("just pushed");
        tracing::info!(
            round,
            rollouts = last.rollouts,
            successes = last.successes,
            never_lifted = last.never_lifted,
            not_released = last.not_released,
            labelled = last.labelled,
            unlabelled = last.unlabelled,
            "DAgger"
        );
    }
    unreachable!("the last round returns")
}

/// The job (and file stem) of DAgger round `round` of `rounds`: `policy-r<k>`, the last `policy`.
pub(super) fn policy_job(round: usize, rounds: usize) -> String {
    if round == rounds { "policy".to_owned() } else { format!("policy-r{round}") }
}

/// The servo-command model's job (`models/jobs/command_model.json`).
pub(super) const COMMANDS_JOB: &str = "commands";

/// The jobs of the policy's rounds, in order (the last is `policy`).
pub(super) fn job_ids(config: &super::Exp3Config) -> Vec<String> {
    let rounds = config.models.policy.dagger_rounds;
    (0..=rounds).map(|r| policy_job(r, rounds)).collect()
}

/// The policy's rounds for the run's graph, a chain after `after`; returns the last one's id.
pub(super) fn graph(g: &mut Graph, config: &super::Exp3Config, rows: usize, after: &[String]) -> String {
    let p = &config.models.policy;
    let layout = causarm_layout::Layout::experiment_3();
    let params =
        crate::jobs::dense_params(layout.state_dim() + GOAL_FEATURES.len(), &p.net.hidden, layout.action_dim());
    let rollouts = Cost::REFERENCE.sim((rows / 35 * config.routine.max_steps) as u64);
    for round in 0..=p.dagger_rounds {
        let name = policy_job(round, p.dagger_rounds);
        let files = ["ckpt", "json"].map(|e| format!("models/jobs/{name}.{e}")).to_vec();
        let cost =
            Cost::REFERENCE.train(p.train.epochs, rows, params) + if round > 0 { rollouts * round as f64 } else { 0.0 };
        let before = if round == 0 { after.to_vec() } else { vec![policy_job(round - 1, p.dagger_rounds)] };
        g.add("policy", vec![crate::jobs::Job::new(&name, &files, cost)], &before);
    }
    policy_job(p.dagger_rounds, p.dagger_rounds)
}

/// The training episodes whose goals a run may be asked for, and every training episode's
/// transitions as rows: `s(t)`, the goal's features and
/// the target (the recorded action, or the recorded command in the joints' place; the magnet
/// column as the level the routine wants, +1 on and -1 off, not the switch it flicked).
fn demonstrations(cx: &Context, data: &TmData) -> Result<(Vec<Demo>, Rows)> {
    let layout = &cx.data.layout;
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let size = cx.config.routine.scene.cube_size_m;
    let joints = layout.require_action(JOINTS)?.1;
    let magnet = layout.action_range(MAGNET).map(|r| r.start);
    let output = cx.config.models.policy.output;
    let effector = layout.require_state(EFFECTOR_POSITION)?.1;
    let train: HashSet<u64> = data.train.episodes().iter().copied().collect();
    let dataset = Dataset::open(cx.run.data()).context("opening the experiment's data")?;
    let mut scene = Scene::new(causarm_datagen::Routine::scene_config(&cx.config.routine))?;
    let mut demos = Vec::new();
    let mut rows = Rows { states: Vec::new(), goals: Vec::new(), targets: Vec::new(), largest_joint_label: 0.0 };
    for e in dataset.episodes() {
        let e = e?;
        if !train.contains(&e.id) {
            continue;
        }
        let steps = e.actions.len() / ad;
        let goal = Goal::from_states(layout, &e.states[..sd], &e.states[steps * sd..], size)
            .with_context(|| format!("the goal of training episode {}", e.id))?;
        // The points the routine sent the magnet to, replayed bit for bit from its seed.
        let mut waypoints = Vec::new();
        if output == PolicyOutput::Effector {
            let (routine, seed) = (&cx.config.routine, cx.config.datagen.seed);
            causarm_datagen::replay_episode(routine, &mut scene, e.id, seed, &mut |_, _, action| {
                waypoints.push(action.waypoint_m);
                true
            })
            .with_context(|| format!("replaying training episode {}", e.id))?;
            ensure!(waypoints.len() == steps, "training episode {} replays to another length", e.id);
        }
        let mut level = -1.0;
        for t in 0..steps {
            let state = &e.states[t * sd..(t + 1) * sd];
            let mut target = e.actions[t * ad..(t + 1) * ad].to_vec();
            if let Some(m) = magnet {
                if target[m] != 0.0 {
                    level = target[m].signum();
                }
                target[m] = level;
            }
            match output {
                PolicyOutput::Actions => {}
                PolicyOutput::Commands => {
                    let n = joints.len();
                    target[joints.clone()].copy_from_slice(&e.commands[t * n..(t + 1) * n]);
                }
                PolicyOutput::Effector => {
                    let w = waypoints
                        .get(t)
                        .copied()
                        .flatten()
                        .with_context(|| format!("episode {} step {t} has no waypoint", e.id))?;
                    let ef = &state[effector.clone()];
                    target.splice(joints.clone(), (0..3).map(|i| w[i] - ef[i]));
                }
            }
            if output == PolicyOutput::Commands {
                rows.largest_joint_label = rows.largest_joint_label.max(largest_joint_label(&target[joints.clone()]));
            }
            rows.push(layout, state, &goal.resolve(layout, state, size)?, &target)?;
        }
        if goal.check(layout, &e.states[..sd], &cx.config.routine.scene).is_ok() {
            demos.push(Demo { id: e.id, goal });
        }
    }
    demos.sort_by_key(|d| d.id);
    Ok((demos, rows))
}

/// One DAgger round: `policy` run from every demonstration's start toward its goal, each state
/// it acted in labelled with the routine's own action there (as `demonstrations` labels its
/// rows), the labels appended to `rows` in episode order.
fn dagger_round(
    cx: &Context,
    data: &TmData,
    checkpoint: &Path,
    demos: &[Demo],
    rows: &mut Rows,
) -> Result<DaggerRound> {
    let t = Instant::now();
    let layout = &cx.data.layout;
    let p = &cx.config.models.policy;
    let routine = &cx.config.routine;
    let joints = layout.require_action(JOINTS)?.1;
    let magnet = layout.action_range(MAGNET).map(|r| r.start);
    let mapping = cx.config.models.plan.mapping;
    let config = ExecConfig {
        mode: Mode::ClosedLoop { replan_every: None },
        mapping,
        max_steps: p.max_steps,
        ..ExecConfig::default()
    };
    let exec = match mapping {
        CommandMapping::Learned => Executor::with_command_model(layout.clone(), config, command_model(cx, data)?)?,
        _ => Executor::new(layout.clone(), config)?,
    };
    let seed = cx.config.datagen.seed;
    let output = p.output;
    // A row as `demonstrations` makes them: the magnet as a level, the joints' place as the
    // output has it (the effector's displacement, or the routine's command offsets).
    let label = |expert: &mut PlacementExpert, scene: &Scene, goal: &ResolvedGoal| -> Vec<f64> {
        let obs = scene.observe();
        let (moves, switch) = if output == PolicyOutput::Effector {
            let step = expert.next(scene, &obs, goal.cube, goal.position_m);
            ((0..3).map(|i| step.waypoint_m[i] - obs.effector_position_m[i]).collect::<Vec<_>>(), step.magnet)
        } else {
            let a = expert.act(scene, &obs, goal.cube, goal.position_m);
            (a.joints.iter().zip(&obs.joints).map(|(t, q)| t - q).collect(), a.magnet)
        };
        let mut row = vec![0.0; layout.action_dim()];
        if let Some(m) = magnet {
            row[m] = if switch == MagnetSwitch::Off { -1.0 } else { 1.0 };
        }
        row.splice(joints.clone(), moves);
        row
    };
    let chunks: Vec<&[Demo]> = demos.chunks(ROLLOUT_CHUNK).collect();
    let device = cx.device;
    // Each worker loads its own policy: nothing is shared across the worker threads.
    let cube_z = [OBJECT1_POSITION, OBJECT2_POSITION].map(|g| layout.state_range(g).map_or(0, |r| r.start + 2));
    let runs = run_jobs(chunks.len(), cpu_threads(), |c| -> Result<Vec<(Fate, Vec<Labelled>)>> {
        let policy = Policy::load_for(checkpoint, layout, device)
            .with_context(|| format!("loading {}", checkpoint.display()))?;
        let controller = GoalPolicy::new(&policy)?;
        let mut scene = Scene::new(causarm_datagen::Routine::scene_config(routine))?;
        let mut out = Vec::with_capacity(chunks[c].len());
        for d in chunks[c] {
            let mut expert = routine.expert();
            let (run, labelled) = exec
                .execute_controller_labelled(
                    &mut scene,
                    Start::episode(seed, d.id),
                    &d.goal,
                    &controller,
                    &mut |s, g| Ok(label(&mut expert, s, g)),
                )
                .with_context(|| format!("DAgger rollout of training episode {}", d.id))?;
            let sd = layout.state_dim();
            let z = cube_z[run.task.moved_cube];
            let lifted = run.executed.chunks_exact(sd).any(|s| s[z] > run.executed[z] + 0.01);
            let fate = match (run.success, lifted, run.judgement.magnet_released) {
                (true, _, _) => Fate::Placed,
                (false, false, _) => Fate::NeverLifted,
                (false, true, false) => Fate::NotReleased,
                (false, true, true) => Fate::Missed,
            };
            out.push((fate, labelled));
        }
        Ok(out)
    })?;
    let mut round = DaggerRound {
        train_wall_s: 0.0,
        wall_s: 0.0,
        rollouts: demos.len(),
        successes: 0,
        never_lifted: 0,
        not_released: 0,
        labelled: 0,
        unlabelled: 0,
    };
    for (fate, labelled) in runs.into_iter().flatten() {
        match fate {
            Fate::Placed => round.successes += 1,
            Fate::NeverLifted => round.never_lifted += 1,
            Fate::NotReleased => round.not_released += 1,
            Fate::Missed => {}
        }
        for l in labelled {
            // Where the routine would jump further than it ever does in its own episodes (its
            // IK starting afresh from a pose it never reaches), it is no demonstrator to copy.
            if output == PolicyOutput::Commands
                && largest_joint_label(&l.label[joints.clone()]) > rows.largest_joint_label
            {
                round.unlabelled += 1;
                continue;
            }
            round.labelled += 1;
            rows.push(layout, &l.state, &l.goal, &l.label)?;
        }
    }
    round.wall_s = t.elapsed().as_secs_f64();
    Ok(round)
}

/// How a rollout ended.
#[derive(Debug, Clone, Copy)]
enum Fate {
    Placed,
    NeverLifted,
    NotReleased,
    /// Released, but not within tolerance of the goal.
    Missed,
}

/// The largest magnitude among a row's joint entries.
fn largest_joint_label(joints: &[f64]) -> f64 {
    joints.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Rollouts per scene in a DAgger round.
const ROLLOUT_CHUNK: usize = 25;
