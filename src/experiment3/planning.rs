//! Plans executed in the simulator (beyond the thesis): for each test episode, the scene of its
//! seed (its recorded `s(0)` exactly), its recorded goal `s(T)`, a plan from a planner, actions
//! from the inverse model of the training split (Eq. 4.9), run open loop, closed loop, and closed
//! loop replanning every k steps; judged by [`causarm_plan`]'s rule (the moved cube within 2 cm of
//! its goal, the magnet released, a stack still standing after the settle steps). Beside the
//! trajectory models: the scripted routine's own rate, the recorded states executed with exact
//! actions (the executor's ceiling) and with the IM (the IM on a perfect plan), a straight-line
//! plan and the IM applied once to `[s(0), s(T)]`. Each (planner, mode) is a job of its own
//! (`models/jobs/plan-<planner>-<mode>.json`), reused on a rerun.

mod records;

use super::Exp3Config;
use super::config::Context;
use super::policy::{FRESH_FIRST_INDEX, fresh_goal_seed};
use super::timed::Timed;
use super::tm::{Env, TmData, TmResults, load_tm};
use crate::jobs::{Cost, Graph, Job as GraphJob};
use crate::pipeline::{Job, Task, counter, load_json, save_json};
use anyhow::{Context as _, Result};
use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS, OBJECT1_POSITION, OBJECT2_POSITION};
use causarm_models::{InverseModel, Policy, TrajectoryModel, cpu_threads, run_jobs};
use causarm_plan::{
    ActionModel, CommandMapping, CommandModel, Controller, ExecConfig, Executor, Goal, GoalPolicy, Mode, OracleActions,
    Outcome, Plan, Planner, RecordedPlanner, Start, StraightLine, padding_tail, sample_goal,
};
use causarm_sim::Scene;
pub use records::TmPlanner;
pub(super) use records::{EpisodeRun, PaddingRecord, Paths, PlanResults, PlanRun, PlannerKind, RunMode};
use std::time::Instant;

/// Every (planner, mode) job of the stage.
fn plan_jobs(tm: &TmResults) -> Vec<(PlannerKind, RunMode)> {
    let names = |runs: &[super::tm::TmRun]| runs.iter().map(|r| r.name.clone()).collect::<Vec<_>>();
    plan_jobs_of(&names(&tm.variants), &names(&tm.aided))
}

/// The plans executed, given the names of Table 5.5's trajectory models and the aided study's.
fn plan_jobs_of(variants: &[String], aided: &[String]) -> Vec<(PlannerKind, RunMode)> {
    let mut jobs = Vec::new();
    for v in variants {
        for mode in [RunMode::Open, RunMode::Closed, RunMode::Replan] {
            jobs.push((PlannerKind::Tm(v.clone()), mode));
        }
    }
    for a in aided {
        if !variants.contains(a) {
            jobs.push((PlannerKind::Tm(a.clone()), RunMode::Closed));
        }
    }
    for mode in [RunMode::Open, RunMode::Closed] {
        jobs.push((PlannerKind::RecordedOracle, mode));
        jobs.push((PlannerKind::RecordedOracleTrack, mode));
    }
    jobs.push((PlannerKind::Policy, RunMode::Closed));
    jobs.push((PlannerKind::PolicyFresh, RunMode::Closed));
    for mode in [RunMode::Open, RunMode::Closed] {
        jobs.push((PlannerKind::Recorded, mode));
        jobs.push((PlannerKind::StraightLine, mode));
    }
    jobs.push((PlannerKind::OneStep, RunMode::Open));
    jobs
}

/// `n` indices spread evenly over `0..of` (all of them if `n` is larger).
fn evenly_spaced(of: usize, n: usize) -> Vec<usize> {
    let n = n.min(of);
    (0..n).map(|k| k * of / n).collect()
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Episode `i`'s recorded states `s(0..T)` from the trajectory set (start, then the true rows).
pub(super) fn recorded_states(data: &causarm_models::TrajectorySet, i: usize) -> Vec<f64> {
    let sd = data.layout().state_dim();
    let mut states = f64s(data.starts().row(i));
    states.extend(f64s(&data.padded(i).as_slice()[..data.lengths()[i] * sd]));
    states
}

/// The plans' record (`models/plans.json`), which holds every plan job.
pub(super) const PLANS_JOB: &str = "plans";

/// The file stem of a plan job under `models/jobs/`.
fn plan_stem(planner: &PlannerKind, mode: RunMode) -> String {
    format!("plan-{}-{}", planner.name(), mode.name())
}

/// The job id of a plan job.
fn plan_job(planner: &PlannerKind, mode: RunMode) -> String {
    format!("{PLANS_JOB}/{}-{}", planner.name(), mode.name())
}

/// The plan jobs and their record, for the run's graph.
pub(super) fn graph(g: &mut Graph, config: &Exp3Config, after: &[String]) {
    let m = &config.models;
    let variants: Vec<String> = m.tm.variants.iter().map(|v| format!("v{v}")).collect();
    let aided: Vec<String> = super::tm::aided_names(config).into_iter().map(|(_, _, n)| n).collect();
    let steps = (m.plan.episodes * config.routine.max_steps) as u64;
    let jobs = plan_jobs_of(&variants, &aided)
        .into_iter()
        .map(|(p, mode)| {
            let episodes =
                if p == PlannerKind::PolicyFresh { m.policy.fresh_goals * config.routine.max_steps } else { 0 };
            // Looking ahead on snapshots costs about six steps a step.
            let factor = match p {
                PlannerKind::RecordedOracleTrack => 6.0,
                _ if p.is_policy() => 1.0,
                _ => 2.0,
            };
            let cost = Cost::REFERENCE.sim(steps + episodes as u64) * factor;
            GraphJob::new(plan_job(&p, mode), &[format!("models/jobs/{}.json", plan_stem(&p, mode))], cost)
        })
        .collect();
    let ids = g.add("plans", jobs, after);
    // The record also reads the trajectory models' padding and the test data.
    let after: Vec<String> = ids.into_iter().chain(after.iter().cloned()).collect();
    g.add("plans", vec![GraphJob::new(PLANS_JOB, &["models/plans.json".into()], 5.0)], &after);
}

/// Runs the stage: every job side by side, each reused when saved.
pub(super) fn planning_stage(
    cx: &Context,
    data: &TmData,
    tm: &TmResults,
    im: &InverseModel,
    commands: &CommandModel,
) -> Result<PlanResults> {
    let p = &cx.config.models.plan;
    let layout = cx.data.layout.clone();
    let picked = evenly_spaced(data.test.len(), p.episodes);
    let jobs = plan_jobs(tm);
    let fresh = cx.config.models.policy.fresh_goals;
    let total: usize =
        jobs.iter().map(|(p, _)| if *p == PlannerKind::PolicyFresh { fresh } else { picked.len() }).sum();
    let tick = counter((cx.progress)(&Task::new("plans", total as u64, "episodes")));
    let policy_path = Job::new(&cx.run.jobs()?, "policy").checkpoint;
    let im_path = cx.run.jobs()?.join("im-tm_split.ckpt");
    let env = Env::new(cx);
    let path = |(planner, mode): &(PlannerKind, RunMode)| -> Result<std::path::PathBuf> {
        Ok(env.run.jobs()?.join(format!("{}.json", plan_stem(planner, *mode))))
    };
    let ids: Vec<String> = jobs.iter().map(|(p, m)| plan_job(p, *m)).collect();
    let done = jobs.iter().map(|j| Ok(path(j)?.exists())).collect::<Result<Vec<bool>>>()?;
    let todo = cx.scope.select(&ids, &done)?;
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        let (planner, mode) = &jobs[todo[k]];
        // Each job loads its own models: nothing is shared across the worker threads.
        let im = InverseModel::load_for(&im_path, &layout, env.device)
            .with_context(|| format!("loading {}", im_path.display()))?;
        let tm = match planner {
            PlannerKind::Tm(name) => Some(load_tm(env, name)?),
            _ => None,
        };
        let policy = match planner.is_policy() {
            true => Some(
                Policy::load_for(&policy_path, &layout, env.device)
                    .with_context(|| format!("loading {}", policy_path.display()))?,
            ),
            false => None,
        };
        let models = JobModels { tm: tm.as_ref(), im: &im, policy: policy.as_ref(), commands };
        let run = match planner {
            PlannerKind::PolicyFresh => execute_fresh(env, fresh, &models, &tick)?,
            _ => execute_job(env, data, &picked, planner, *mode, &models, &tick)?,
        };
        save_json(&path(&jobs[todo[k]])?, run)?;
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    let runs = jobs
        .iter()
        .map(|j| {
            let p = path(j)?;
            load_json::<PlanRun>(&p)?.with_context(|| format!("{} is missing", p.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let runs_wall_s: f64 = runs.iter().map(|r| r.wall_s).sum();
    let t = Instant::now();
    let mut padding = Vec::new();
    for v in &tm.variants {
        padding.push(padding_record(env, data, &v.name, im)?);
    }
    let joints = layout.require_action(JOINTS)?.1;
    let test = super::tm::episode_transitions(cx.data, data.test.episodes());
    let data_joint_norm = (0..test.len())
        .map(|r| test.actions.row(r)[joints.clone()].iter().map(|a| f64::from(*a).powi(2)).sum::<f64>().sqrt())
        .sum::<f64>()
        / test.len().max(1) as f64;
    let summary: Option<causarm_datagen::Summary> = load_json(&cx.run.data().join("summary.json"))?;
    Ok(PlanResults {
        executed: picked.iter().map(|&i| data.test.episodes()[i]).collect(),
        runs,
        padding,
        data_joint_norm,
        routine_success: summary.and_then(|s| s.place_success_rate),
        wall_s: runs_wall_s + t.elapsed().as_secs_f64(),
    })
}

/// The models a planning job runs with (each job loads its own).
struct JobModels<'a> {
    tm: Option<&'a TrajectoryModel>,
    im: &'a InverseModel,
    policy: Option<&'a Policy>,
    commands: &'a CommandModel,
}

/// The executor of a job: the config's mode, budget and tolerance, and `mapping`.
fn executor(
    cx: Env,
    mode: Mode,
    mapping: CommandMapping,
    max_steps: usize,
    commands: &CommandModel,
) -> Result<Executor> {
    let routine = &cx.config.routine;
    let config = ExecConfig {
        mode,
        mapping,
        max_steps,
        settle_steps: routine.settle_steps,
        tolerance_m: routine.tolerance_m,
        ..ExecConfig::default()
    };
    Ok(Executor::with_command_model(cx.data.layout.clone(), config, commands.clone())?)
}

/// The outcome of one executed episode as the report keeps it.
fn episode_run(episode: u64, length: usize, out: &Outcome) -> EpisodeRun {
    let mean = out.mean_step_error();
    EpisodeRun {
        episode,
        length,
        success: out.success,
        stacking: out.task.stacking,
        cube_error_m: out.judgement.cube_error_m,
        steps: out.steps,
        effector_step_error_m: mean.map(|m| m.effector_m),
        cube_step_error_m: mean.map(|m| m.cube_m),
        ended_early: out.ended_early.is_some(),
    }
}

/// The policy toward `fresh` goals drawn from the routine's goal distribution, each from a
/// fresh start (episode indices from [`FRESH_FIRST_INDEX`], never recorded).
fn execute_fresh(cx: Env, fresh: usize, models: &JobModels, tick: &(dyn Fn() + Sync)) -> Result<PlanRun> {
    let t = Instant::now();
    let layout = &cx.data.layout;
    let routine = &cx.config.routine;
    let policy = GoalPolicy::new(models.policy.context("a policy job has its policy")?)?;
    let mapping = cx.config.models.plan.mapping;
    let exec = executor(
        cx,
        Mode::ClosedLoop { replan_every: None },
        mapping,
        cx.config.models.policy.max_steps,
        models.commands,
    )?;
    let timed = Timed::new(&policy as &dyn Controller);
    let mut scene = Scene::new(causarm_datagen::Routine::scene_config(routine))?;
    let mut episodes = Vec::with_capacity(fresh);
    let seed = cx.config.datagen.seed;
    for k in 0..fresh as u64 {
        let index = FRESH_FIRST_INDEX + k;
        let start = causarm_datagen::episode_seed(seed, index);
        let state = scene.reset(start)?.state(layout)?;
        let goal = sample_goal(fresh_goal_seed(seed, k), layout, &state, &routine.scene, routine.stack_probability)?;
        let out = exec
            .execute_controller(&mut scene, Start::Seed(start), &goal, &timed)
            .with_context(|| format!("executing fresh goal {k} ({goal})"))?;
        episodes.push(episode_run(index, 0, &out));
        tick();
    }
    let executed_steps = episodes.iter().map(|e| e.steps).sum();
    Ok(PlanRun {
        planner: PlannerKind::PolicyFresh,
        mode: RunMode::Closed,
        episodes,
        paths: Vec::new(),
        wall_s: t.elapsed().as_secs_f64(),
        mapping: exec.mapping_name_for(&policy),
        plan_s: timed.spent_s.get(),
        executed_steps,
    })
}

/// One job's episodes, executed in a scene of its own.
fn execute_job(
    cx: Env,
    data: &TmData,
    picked: &[usize],
    planner: &PlannerKind,
    mode: RunMode,
    models: &JobModels,
    tick: &(dyn Fn() + Sync),
) -> Result<PlanRun> {
    let (tm, im) = (models.tm, models.im);
    let t = Instant::now();
    let p = &cx.config.models.plan;
    let layout = &cx.data.layout;
    let steps = cx.config.models.tm.steps;
    let routine = &cx.config.routine;
    let exec_mode = match mode {
        RunMode::Open => Mode::OpenLoop,
        RunMode::Closed => Mode::ClosedLoop { replan_every: None },
        RunMode::Replan => Mode::ClosedLoop { replan_every: Some(p.replan_every) },
    };
    let mapping = planner.mapping(p.mapping);
    let budget = if planner.is_policy() { cx.config.models.policy.max_steps } else { steps };
    let exec = executor(cx, exec_mode, mapping, budget, models.commands)?;
    let policy = models.policy.map(GoalPolicy::new).transpose()?;
    let size = routine.scene.cube_size_m;
    let mut plan_s = 0.0;
    let mut scene = Scene::new(causarm_datagen::Routine::scene_config(routine))?;
    let oracle = OracleActions::new(layout.clone())?;
    let straight = StraightLine::new(layout.clone(), steps)?;
    let one_step = StraightLine::new(layout.clone(), 1)?;
    let effector = layout.require_state(EFFECTOR_POSITION)?.1;
    let cubes = [layout.require_state(OBJECT1_POSITION)?.1, layout.require_state(OBJECT2_POSITION)?.1];
    let sd = layout.state_dim();
    let xyz = |rows: &[f64], r: &std::ops::Range<usize>| -> Vec<[f64; 3]> {
        rows.chunks_exact(sd).map(|s| [s[r.start], s[r.start + 1], s[r.start + 2]]).collect()
    };
    let mut episodes = Vec::with_capacity(picked.len());
    let mut paths = Vec::new();
    for &i in picked {
        let id = data.test.episodes()[i];
        let recorded = recorded_states(&data.test, i);
        let goal = &recorded[recorded.len() - sd..];
        if let Some(policy) = &policy {
            let goal = Goal::from_states(layout, &recorded[..sd], goal, size)?;
            let timed = Timed::new(policy as &dyn Controller);
            let out = exec
                .execute_controller(&mut scene, Start::episode(cx.config.datagen.seed, id), &goal, &timed)
                .with_context(|| format!("executing test episode {id} (policy toward {goal})"))?;
            plan_s += timed.spent_s.get();
            episodes.push(episode_run(id, data.test.lengths()[i], &out));
            tick();
            continue;
        }
        let replay;
        let tm_planner;
        let (plan_from, actions): (&dyn Planner, &dyn ActionModel) = match planner {
            PlannerKind::Tm(_) => {
                tm_planner = TmPlanner::new(tm.context("a trajectory-model job has its model")?);
                (&tm_planner, im)
            }
            PlannerKind::RecordedOracle | PlannerKind::RecordedOracleTrack | PlannerKind::Recorded => {
                replay = RecordedPlanner::new(layout.clone(), recorded.clone())?;
                let actions: &dyn ActionModel = if *planner == PlannerKind::Recorded { im } else { &oracle };
                (&replay, actions)
            }
            PlannerKind::StraightLine => (&straight, im),
            PlannerKind::OneStep => (&one_step, im),
            PlannerKind::Policy | PlannerKind::PolicyFresh => unreachable!("policies ran above"),
        };
        let (timed_plan, timed_actions) = (Timed::new(plan_from), Timed::new(actions));
        let out = exec
            .execute(&mut scene, Start::episode(cx.config.datagen.seed, id), goal, &timed_plan, &timed_actions)
            .with_context(|| format!("executing test episode {id} ({} plan, {})", planner.name(), mode.name()))?;
        plan_s += timed_plan.spent_s.get() + timed_actions.spent_s.get();
        episodes.push(episode_run(id, data.test.lengths()[i], &out));
        if tm.is_some() && paths.len() < p.figure_episodes {
            let cube = &cubes[out.task.moved_cube];
            paths.push(Paths {
                episode: id,
                planned_effector: xyz(&out.planned, &effector),
                executed_effector: xyz(&out.executed, &effector),
                planned_cube: xyz(&out.planned, cube),
                executed_cube: xyz(&out.executed, cube),
                goal: out.task.goal_m,
            });
        }
        tick();
    }
    let executed_steps = episodes.iter().map(|e| e.steps).sum();
    Ok(PlanRun {
        planner: planner.clone(),
        mode,
        episodes,
        paths,
        wall_s: t.elapsed().as_secs_f64(),
        mapping: match &policy {
            Some(policy) => exec.mapping_name_for(policy),
            None => mapping.name(),
        },
        plan_s,
        executed_steps,
    })
}

/// Eq. 4.10 for one trajectory model over every test episode.
fn padding_record(cx: Env, data: &TmData, name: &str, im: &InverseModel) -> Result<PaddingRecord> {
    let tm = load_tm(cx, name)?;
    let layout = &cx.data.layout;
    let sd = layout.state_dim();
    let joints = layout.require_action(JOINTS)?.1;
    let ad = layout.action_dim();
    let plans = tm.predict_set(&data.test)?;
    let (mut n, mut tail, mut tail_joint, mut max) = (0usize, 0.0, 0.0, 0.0f64);
    let (mut true_sum, mut true_n) = (0.0, 0usize);
    for (i, plan) in plans.iter().enumerate() {
        let length = data.test.lengths()[i];
        let plan = Plan::new(layout, f64s(plan.as_slice()))?;
        let t = padding_tail(im, &plan, length)?;
        if let (Some(m), Some(j), Some(x)) = (t.mean_norm, t.mean_joint_norm, t.max_norm) {
            n += 1;
            tail += m;
            tail_joint += j;
            max = max.max(x);
        }
        // The IM's actions on the true steps: from s(0), s^(1..T-1) to s^(1..T).
        let mut from = f64s(data.test.starts().row(i));
        from.extend_from_slice(&plan.states()[..(length - 1) * sd]);
        let actions = im.actions(&from, &plan.states()[..length * sd])?;
        for a in actions.chunks_exact(ad) {
            true_sum += a[joints.clone()].iter().map(|x| x * x).sum::<f64>().sqrt();
            true_n += 1;
        }
    }
    let mean = |s: f64, n: usize| if n > 0 { s / n as f64 } else { f64::NAN };
    Ok(PaddingRecord {
        tm: name.to_owned(),
        episodes: n,
        tail_norm: mean(tail, n),
        tail_joint_norm: mean(tail_joint, n),
        tail_max_norm: max,
        true_joint_norm: mean(true_sum, true_n),
    })
}
