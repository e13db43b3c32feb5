//! `causarm plan RUN --goal "obj1 on obj2"`: a goal a user gives, run by an experiment-3 run's
//! goal-conditioned policy through its learned servo-command model (no look-ahead in the
//! simulator), from a fresh start that no recorded episode shares. Writes the outcome as JSON
//! and, with the `render` feature, a clip of the execution.

use crate::experiment3::FRESH_FIRST_INDEX;
use crate::pipeline::{Job, RunDir, load_json, write_atomic};
use anyhow::{Context, Result, bail};
use causarm_datagen::Routine;
use causarm_models::{Policy, default_device};
use causarm_plan::{CommandModel, ExecConfig, Executor, Goal, GoalPolicy, Mode, Outcome, Start};
use causarm_sim::Scene;
use serde::{Deserialize, Serialize};

/// What `causarm plan` runs.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalRequest {
    /// The goal as the user wrote it (`obj1 on obj2`, `obj1 at X,Y`).
    pub goal: String,
    /// Which fresh start: the scene of episode index `2^40 + start` of the run's seed.
    pub start: u64,
}

/// What `causarm plan` wrote (`plans/<stem>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GoalOutcome {
    /// The goal, parsed and printed back.
    pub goal: String,
    /// The fresh start's episode index and seed.
    pub start_index: u64,
    pub start_seed: u64,
    /// The servo-command mapping's name.
    pub mapping: String,
    /// The executor's outcome.
    pub outcome: Outcome,
    /// The clip (GIF, contact sheet), relative to the run, when drawn.
    pub clip: Option<(String, String)>,
}

/// Runs `request` with the models of the experiment-3 run in `run`.
pub fn run_goal(run: &RunDir, request: &GoalRequest) -> Result<GoalOutcome> {
    let config = crate::render::run_config(run)?;
    let crate::ExperimentConfig::Three(config) = config else {
        bail!("{} is not an experiment-3 run: only experiment 3 trains a policy", run.root().display());
    };
    let routine = &config.routine;
    let layout = routine.layout();
    let jobs = run.root().join("models").join("jobs");
    let commands_path = jobs.join("command_model.json");
    let commands: CommandModel = load_json(&commands_path)?
        .with_context(|| format!("{} is missing: run the experiment first", commands_path.display()))?;
    let policy_path = Job::new(&jobs, "policy").checkpoint;
    let policy = Policy::load_for(&policy_path, &layout, &default_device())
        .with_context(|| format!("loading {} (run the experiment first)", policy_path.display()))?;
    let controller = GoalPolicy::new(&policy)?;
    let cubes = routine.scene.cubes;
    let goal = Goal::parse(&request.goal, cubes)?;
    let exec_config = ExecConfig {
        mode: Mode::ClosedLoop { replan_every: None },
        mapping: config.models.plan.mapping,
        max_steps: config.models.policy.max_steps,
        settle_steps: routine.settle_steps,
        tolerance_m: routine.tolerance_m,
        ..ExecConfig::default()
    };
    let exec = Executor::with_command_model(layout.clone(), exec_config, commands)?;
    let mut scene = Scene::new(routine.scene_config())?;
    let start_index = FRESH_FIRST_INDEX + request.start;
    let start_seed = causarm_datagen::episode_seed(config.datagen.seed, start_index);
    let state = scene.reset(start_seed)?.state(&layout)?;
    goal.check(&layout, &state, scene.config()).with_context(|| format!("the goal `{}`", request.goal))?;
    let stem = format!("plan-{}-start{}", slug(&goal.to_string()), request.start);
    let (outcome, clip) = execute(run, &exec, &mut scene, Start::Seed(start_seed), &goal, &controller, &stem)?;
    let result = GoalOutcome {
        goal: goal.to_string(),
        start_index,
        start_seed,
        mapping: exec.mapping_name_for(&controller),
        outcome,
        clip,
    };
    let dir = run.root().join("plans");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(&result).context("serialising the outcome")?;
    write_atomic(&dir.join(format!("{stem}.json")), json)?;
    Ok(result)
}

/// A file-name form of a goal: `obj1 at 0.100,0.550` -> `obj1-at-0.100_0.550`.
fn slug(goal: &str) -> String {
    goal.chars()
        .map(|c| {
            if c == ' ' {
                '-'
            } else if c == ',' {
                '_'
            } else {
                c
            }
        })
        .collect()
}

#[cfg(feature = "render")]
fn execute(
    run: &RunDir,
    exec: &Executor,
    scene: &mut Scene,
    start: Start<'_>,
    goal: &Goal,
    controller: &GoalPolicy<'_>,
    stem: &str,
) -> Result<(Outcome, Option<(String, String)>)> {
    use causarm_sim::render::{Camera, Renderer};
    let mut renderer = Renderer::new(scene, 480, 360)?;
    let mut frames = Vec::new();
    let mut failure = None;
    let outcome = exec.execute_controller_observed(scene, start, goal, controller, &mut |s| {
        if failure.is_none() {
            match renderer.render(s, Camera::from_name("front").expect("a known camera")) {
                Ok(f) => frames.push(f),
                Err(e) => failure = Some(e),
            }
        }
    })?;
    if let Some(e) = failure {
        return Err(e).context("drawing the executed plan");
    }
    let delay_cs = ((scene.config().step_duration_s() * 100.0).round() as u16).max(1);
    let clip = crate::render::write_clip(run, stem, &frames, delay_cs, 12)?;
    Ok((outcome, Some(clip)))
}

#[cfg(not(feature = "render"))]
fn execute(
    _run: &RunDir,
    exec: &Executor,
    scene: &mut Scene,
    start: Start<'_>,
    goal: &Goal,
    controller: &GoalPolicy<'_>,
    _stem: &str,
) -> Result<(Outcome, Option<(String, String)>)> {
    Ok((exec.execute_controller(scene, start, goal, controller)?, None))
}
