//! The executor: a plan turned into actions and run in the simulator, open or closed loop.

use crate::action::{ActionModel, check_same_layout};
use crate::command::{CommandHistory, CommandModel};
use crate::error::{PlanError, Result};
use crate::judge::{GOAL_TOLERANCE_M, Judgement, Task, cube_positions};
use crate::planner::{Plan, PlanRequest, Planner};
use crate::states::{check_state, summarise};
use causarm_layout::groups::{EFFECTOR_POSITION, JOINTS, MAGNET};
use causarm_layout::{Layout, wrap_angle};
use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneState, SimError, StepOutcome};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// How the actions are computed from the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Eq. 4.9: the whole sequence `a^(t) = AM[s^(t), s^(t+1)]`, `s^(0) = s(0)`, computed up front
    /// from the plan alone (one batched model call), then executed blind.
    OpenLoop,
    /// Each step's action from the *observed* state and the next planned state,
    /// `a(t) = AM[s(t), s^(t+1)]`, so a step that fell short is made up by the next one.
    ClosedLoop {
        /// Replan every `k` steps (at `t = k, 2k, ...`) from the observed state: the planner's
        /// new plan replaces the rest of the old one (cut to the steps left in the budget).
        /// `None`: never replan.
        replan_every: Option<usize>,
    },
}

/// How an action's joint change `a_0..a_6` (the change *achieved* in one step, as the data
/// records it) becomes the servo command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandMapping {
    /// Servo targets `theta(t) + a`: the observed joints plus the change. The servos lag (in one
    /// 42 ms step a joint covers only part of the way, depending on its velocity), so each step
    /// achieves less than `a`.
    Delta,
    /// Servo targets `theta(t) + gain a`: a fixed lead for the servos' lag, no model of the arm
    /// (the scripted routine's commands were 2-3 times the change they achieved).
    Scaled {
        /// The factor (> 0; 1 is `Delta`).
        gain: f64,
    },
    /// The command whose *achieved* change is `a`: a low-level tracking controller that knows the
    /// arm's dynamics, as a real robot's joint controller does. It tries the step on a snapshot
    /// of the scene: once with `theta(t) + a`, once per joint nudged by 1e-4 rad (the Jacobian of
    /// the achieved change in the command), then `newton_steps` Newton corrections; it keeps the
    /// command whose achieved change is closest to `a` and restores the scene before the real
    /// step (`8 + newton_steps` tries for the iiwa's 7 joints, fewer when the plain step already
    /// achieves `a`). The cubes and the magnet are simulated in the tries as in the real step;
    /// only the joint change is aimed at.
    Track {
        /// Newton corrections after the Jacobian (>= 1).
        newton_steps: usize,
    },
    /// Servo targets `theta(t) + e(t)` from a [`CommandModel`] fitted on recorded commands:
    /// `e(t)` from the wanted change, the last achieved change and the last command, all known
    /// to the robot; the simulator is only observed, never tried ahead. The executor needs the
    /// model ([`Executor::with_command_model`]).
    Learned,
}

impl CommandMapping {
    /// A short name for tables and file names (`delta`, `scaled_2`, `track_6`, `learned`).
    pub fn name(&self) -> String {
        match self {
            CommandMapping::Delta => "delta".into(),
            CommandMapping::Scaled { gain } => format!("scaled_{gain}"),
            CommandMapping::Track { newton_steps } => format!("track_{newton_steps}"),
            CommandMapping::Learned => "learned".into(),
        }
    }

    /// Whether the mapping looks ahead in the simulator (restores snapshots), which a robot
    /// cannot: true only for [`CommandMapping::Track`], the upper bound.
    pub fn looks_ahead(&self) -> bool {
        matches!(self, CommandMapping::Track { .. })
    }
}

/// How a plan is executed and judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExecConfig {
    /// Open or closed loop.
    pub mode: Mode,
    /// Action to servo command.
    pub mapping: CommandMapping,
    /// The step budget: a first plan longer than this is an error; execution stops here.
    pub max_steps: usize,
    /// Steps simulated after the plan, holding the arm still (servo targets at the observed
    /// joints, magnet kept), before judging: a stack must still stand then. The thesis's rule:
    /// two.
    pub settle_steps: usize,
    /// The moved cube must end within this distance of its goal (m).
    pub tolerance_m: f64,
    /// `a_mgt` above this switches the magnet on, below minus this off, else keeps it.
    pub magnet_threshold: f64,
}

impl Default for ExecConfig {
    fn default() -> Self {
        ExecConfig {
            mode: Mode::ClosedLoop { replan_every: None },
            mapping: CommandMapping::Learned,
            max_steps: 60,
            settle_steps: 2,
            tolerance_m: GOAL_TOLERANCE_M,
            magnet_threshold: 0.5,
        }
    }
}

impl ExecConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(PlanError::Config { field, reason });
        if self.max_steps == 0 {
            return bad("max_steps", "the budget must allow at least one step".into());
        }
        if let Mode::ClosedLoop { replan_every: Some(0) } = self.mode {
            return bad("mode.replan_every", "replanning every 0 steps; use None to never replan".into());
        }
        if let CommandMapping::Scaled { gain } = self.mapping
            && !(gain.is_finite() && gain > 0.0)
        {
            return bad("mapping.gain", format!("{gain} must be positive"));
        }
        if let CommandMapping::Track { newton_steps: 0 } = self.mapping {
            return bad("mapping.newton_steps", "tracking needs at least one Newton step".into());
        }
        if !(self.tolerance_m.is_finite() && self.tolerance_m > 0.0) {
            return bad("tolerance_m", format!("{} m must be positive", self.tolerance_m));
        }
        if !(self.magnet_threshold.is_finite() && self.magnet_threshold > 0.0 && self.magnet_threshold < 1.0) {
            return bad("magnet_threshold", format!("{} is not in (0, 1)", self.magnet_threshold));
        }
        Ok(())
    }
}

/// Where execution starts.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// `scene.reset(seed)`: for a recorded episode, its seed
    /// [`episode_seed`](causarm_datagen::episode_seed)`(run_seed, index)` gives its `s(0)`
    /// exactly ([`Start::episode`]).
    Seed(u64),
    /// A snapshot of the world ([`Scene::snapshot`]).
    State(&'a SceneState),
}

impl Start<'_> {
    /// The start of episode `index` of a data-generation run seeded `run_seed`.
    pub fn episode(run_seed: u64, index: u64) -> Self {
        Start::Seed(causarm_datagen::episode_seed(run_seed, index))
    }
}

/// How far an executed state is from the planned one it aimed at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepError {
    /// Distance of the effector from its planned position (m).
    pub effector_m: f64,
    /// Distance of the moved cube from its planned position (m).
    pub cube_m: f64,
    /// Mean absolute joint error, wrapped (rad).
    pub joints_rad: f64,
}

/// What an execution did and how it is judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// The verdict after the plan and the settle steps (false whenever the run ended early).
    pub success: bool,
    /// The task the goal set.
    pub task: Task,
    /// The judgement of the final state (after the settle steps).
    pub judgement: Judgement,
    /// The moved cube's distance from its goal when the plan's last step was done (m).
    pub cube_error_at_plan_end_m: f64,
    /// Plan steps executed (not counting the settle steps).
    pub steps: usize,
    /// Times the planner was asked again (closed loop with replanning).
    pub replans: usize,
    /// Per executed step `t = 1..=steps`: the observed `s(t)` against the planned state aimed at.
    pub step_errors: Vec<StepError>,
    /// The observed states `s(0..=steps)`, then those of the settle steps, row-major.
    pub executed: Vec<f64>,
    /// The planned state aimed at in each executed step (`steps` rows), row-major.
    pub planned: Vec<f64>,
    /// Why the run stopped before the plan's end, if it did (an unstable simulation).
    pub ended_early: Option<String>,
}

impl Outcome {
    /// An outcome before the first step from `start`, with room for `steps` planned steps.
    pub(crate) fn begin(task: Task, start: Vec<f64>, steps: usize) -> Self {
        let sd = start.len();
        Outcome {
            success: false,
            task,
            judgement: Judgement { success: false, cube_error_m: f64::NAN, magnet_released: false, on_top: None },
            cube_error_at_plan_end_m: f64::NAN,
            steps: 0,
            replans: 0,
            step_errors: Vec::with_capacity(steps),
            executed: start,
            planned: Vec::with_capacity(steps * sd),
            ended_early: None,
        }
    }

    /// The mean of each [`StepError`] field over the executed steps (`None` if none ran).
    pub fn mean_step_error(&self) -> Option<StepError> {
        let n = self.step_errors.len();
        (n > 0).then(|| {
            let mean = |f: fn(&StepError) -> f64| self.step_errors.iter().map(f).sum::<f64>() / n as f64;
            StepError {
                effector_m: mean(|e| e.effector_m),
                cube_m: mean(|e| e.cube_m),
                joints_rad: mean(|e| e.joints_rad),
            }
        })
    }
}

/// Executes plans in a scene of `layout`'s world (see the crate docs for the design).
#[derive(Debug, Clone)]
pub struct Executor {
    pub(crate) layout: Layout,
    pub(crate) config: ExecConfig,
    pub(crate) joints: Range<usize>,
    pub(crate) action_joints: Range<usize>,
    pub(crate) magnet_action: Option<usize>,
    pub(crate) effector: Range<usize>,
    cubes: Vec<Range<usize>>,
    commands: Option<CommandModel>,
}

impl Executor {
    /// An executor for states of `layout` (it needs `joints`, `effector_position`, the cubes'
    /// positions, a `joints` action group and, for the magnet, a `magnet` action group).
    ///
    /// [`CommandMapping::Learned`] (the default) needs its model: build the executor with
    /// [`Executor::with_command_model`] instead.
    pub fn new(layout: Layout, config: ExecConfig) -> Result<Self> {
        config.validate()?;
        if config.mapping == CommandMapping::Learned {
            return Err(PlanError::Config {
                field: "mapping",
                reason: "the learned command mapping needs a fitted CommandModel (Executor::with_command_model)".into(),
            });
        }
        Self::build(layout, config, None)
    }

    /// An executor whose [`CommandMapping::Learned`] uses `commands` (a model of the layout's
    /// joints; with another mapping the model is kept but unused).
    pub fn with_command_model(layout: Layout, config: ExecConfig, commands: CommandModel) -> Result<Self> {
        Self::build(layout, config, Some(commands))
    }

    fn build(layout: Layout, config: ExecConfig, commands: Option<CommandModel>) -> Result<Self> {
        config.validate()?;
        let joints = layout.require_state(JOINTS)?.1;
        let action_joints = layout.require_action(JOINTS)?.1;
        let effector = layout.require_state(EFFECTOR_POSITION)?.1;
        let cubes = cube_positions(&layout)?;
        let magnet_action = layout.action_range(MAGNET).map(|r| r.start);
        if let Some(m) = &commands
            && m.joints() != action_joints.len()
        {
            return Err(PlanError::Config {
                field: "commands",
                reason: format!("a command model of {} joints for {} joint actions", m.joints(), action_joints.len()),
            });
        }
        Ok(Executor { layout, config, joints, action_joints, magnet_action, effector, cubes, commands })
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The config.
    pub fn config(&self) -> &ExecConfig {
        &self.config
    }

    /// Runs the plan `planner` gives from `start` toward `goal` (a state of the layout) with the
    /// actions of `model`, on `scene`, and judges the result. An unstable simulation ends the run
    /// as a failure ([`Outcome::ended_early`]); bad input (a plan of another width, too long, a
    /// NaN, a model of another layout, a goal that moves no cube) is an error.
    pub fn execute(
        &self,
        scene: &mut Scene,
        start: Start<'_>,
        goal: &[f64],
        planner: &dyn Planner,
        model: &dyn ActionModel,
    ) -> Result<Outcome> {
        check_same_layout(&self.layout, model)?;
        if planner.layout() != &self.layout {
            return Err(PlanError::LayoutMismatch {
                expected: summarise(&self.layout),
                found: format!("{} (the planner's)", summarise(planner.layout())),
            });
        }
        check_state(&self.layout, "goal state", goal)?;
        let obs = self.start(scene, start)?;
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        let mut state = obs.state(&self.layout)?;
        let task = Task::from_states(&self.layout, &state, goal, scene.config().cube_size_m)?;
        let budget = self.config.max_steps;
        let mut plan = planner.plan(&PlanRequest { start: &state, goal, step: 0, remaining: budget })?;
        self.check_plan(&plan)?;
        if plan.len() > budget {
            return Err(PlanError::Length {
                what: "plan".into(),
                got: plan.len(),
                reason: format!("more than the executor's budget, max_steps = {budget}"),
            });
        }
        let open_loop = match self.config.mode {
            Mode::OpenLoop => {
                let mut from = state.clone();
                from.extend_from_slice(&plan.states()[..(plan.len() - 1) * sd]);
                Some(model.actions(&from, plan.states())?)
            }
            Mode::ClosedLoop { .. } => None,
        };
        let replan_every = match self.config.mode {
            Mode::ClosedLoop { replan_every } => replan_every,
            Mode::OpenLoop => None,
        };
        let mut out = Outcome::begin(task, state.clone(), plan.len());
        let mut offset = 0;
        let mut t = 0;
        let mut history = CommandHistory::at_rest(self.action_joints.len());
        while t < budget && t - offset < plan.len() {
            if let Some(k) = replan_every
                && t > 0
                && t.is_multiple_of(k)
            {
                plan = planner.plan(&PlanRequest { start: &state, goal, step: t, remaining: budget - t })?;
                self.check_plan(&plan)?;
                plan = plan.truncated(budget - t);
                offset = t;
                out.replans += 1;
            }
            let target = plan.state(t - offset).to_vec();
            let action = match &open_loop {
                Some(actions) => actions[t * ad..(t + 1) * ad].to_vec(),
                None => model.actions(&state, &target)?,
            };
            let Some(step) = self.step(scene, self.config.mapping, &action, &mut history, &mut out, t)? else { break };
            state = step.observation.state(&self.layout)?;
            out.step_errors.push(self.step_error(&out.task, &state, &target));
            out.executed.extend_from_slice(&state);
            out.planned.extend_from_slice(&target);
            t += 1;
        }
        out.steps = t;
        self.finish(scene, &mut out, state, &mut |_| {})?;
        Ok(out)
    }

    /// One step of `action` through the mapping, the history updated; `None` (and the outcome
    /// marked ended early) when the simulation went unstable.
    pub(crate) fn step(
        &self,
        scene: &mut Scene,
        mapping: CommandMapping,
        action: &[f64],
        history: &mut CommandHistory,
        out: &mut Outcome,
        t: usize,
    ) -> Result<Option<StepOutcome>> {
        match self.apply(scene, mapping, action, history) {
            Ok(step) => {
                *history = CommandHistory { achieved: step.achieved.clone(), commanded: step.commanded.clone() };
                Ok(Some(step))
            }
            Err(SimError::Unstable { time_s, reason }) => {
                out.ended_early = Some(format!("step {t}: unstable simulation at {time_s:.3} s: {reason}"));
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Resets or restores the scene for `start` and checks that its robot fits the layout.
    pub(crate) fn start(&self, scene: &mut Scene, start: Start<'_>) -> Result<causarm_sim::Observation> {
        let obs = match start {
            Start::Seed(seed) => scene.reset(seed)?,
            Start::State(state) => {
                scene.restore(state)?;
                scene.observe()
            }
        };
        if obs.joints.len() != self.action_joints.len() {
            return Err(PlanError::Config {
                field: "layout",
                reason: format!(
                    "{} joint actions, the scene's robot has {} joints",
                    self.action_joints.len(),
                    obs.joints.len()
                ),
            });
        }
        Ok(obs)
    }

    /// The settle steps after the last planned step, then the judgement of the final state.
    pub(crate) fn finish(
        &self,
        scene: &mut Scene,
        out: &mut Outcome,
        mut state: Vec<f64>,
        observe: &mut dyn FnMut(&Scene),
    ) -> Result<()> {
        out.cube_error_at_plan_end_m = self.cube_error(&out.task, &state);
        if out.ended_early.is_none() {
            let hold = vec![0.0; self.action_joints.len()];
            for s in 0..self.config.settle_steps {
                match scene.step(&Command { joints: JointTarget::Delta(&hold), magnet: MagnetSwitch::Keep }) {
                    Ok(step) => {
                        observe(scene);
                        state = step.observation.state(&self.layout)?;
                        out.executed.extend_from_slice(&state);
                    }
                    Err(SimError::Unstable { time_s, reason }) => {
                        out.ended_early = Some(format!("settle step {s}: unstable at {time_s:.3} s: {reason}"));
                        break;
                    }
                    Err(e) => return Err(e.into()),
                }
            }
        }
        out.judgement = out.task.judge(&self.layout, &state, self.config.tolerance_m)?;
        out.success = out.judgement.success && out.ended_early.is_none();
        Ok(())
    }

    fn check_plan(&self, plan: &Plan) -> Result<()> {
        if plan.width() != self.layout.state_dim() {
            return Err(PlanError::Width {
                what: "plan".into(),
                expected: self.layout.state_dim(),
                got: plan.width(),
                layout: summarise(&self.layout),
            });
        }
        Ok(())
    }

    fn cube_error(&self, task: &Task, state: &[f64]) -> f64 {
        let r = &self.cubes[task.moved_cube];
        dist(&state[r.clone()], &task.goal_m)
    }

    fn step_error(&self, task: &Task, state: &[f64], planned: &[f64]) -> StepError {
        let cube = &self.cubes[task.moved_cube];
        let j = self.joints.clone();
        StepError {
            effector_m: dist(&state[self.effector.clone()], &planned[self.effector.clone()]),
            cube_m: dist(&state[cube.clone()], &planned[cube.clone()]),
            joints_rad: j.clone().map(|c| wrap_angle(state[c] - planned[c]).abs()).sum::<f64>() / j.len() as f64,
        }
    }

    /// One step of `action` (a row of the layout's actions) through the command mapping.
    fn apply(
        &self,
        scene: &mut Scene,
        mapping: CommandMapping,
        action: &[f64],
        history: &CommandHistory,
    ) -> Result<StepOutcome, SimError> {
        let wanted = &action[self.action_joints.clone()];
        let magnet = match self.magnet_action.map(|c| action[c]) {
            Some(v) if v > self.config.magnet_threshold => MagnetSwitch::On,
            Some(v) if v < -self.config.magnet_threshold => MagnetSwitch::Off,
            _ => MagnetSwitch::Keep,
        };
        match mapping {
            CommandMapping::Delta => scene.step(&Command { joints: JointTarget::Delta(wanted), magnet }),
            CommandMapping::Scaled { gain } => {
                let scaled: Vec<f64> = wanted.iter().map(|a| gain * a).collect();
                scene.step(&Command { joints: JointTarget::Delta(&scaled), magnet })
            }
            CommandMapping::Track { newton_steps } => crate::track::track(scene, wanted, magnet, newton_steps),
            CommandMapping::Learned => {
                let model = self.commands.as_ref().expect("Executor::new refuses Learned without a model");
                let e = model.command(wanted, history);
                scene.step(&Command { joints: JointTarget::Delta(&e), magnet })
            }
        }
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}
