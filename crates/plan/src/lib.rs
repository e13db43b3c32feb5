//! causarm-plan: plans turned into actions and executed in the simulator (thesis Section 4.4).
//!
//! A **planner** ([`Planner`]) gives, from a start state `s(0)` and a goal state `s(T)`, the
//! planned states `s^(1..L)` (a [`Plan`]). An **action model** ([`ActionModel`]) turns two
//! states into the action between them, `a(t) = AM[s(t), s(t+1)]`: a trained
//! [`InverseModel`](causarm_models::InverseModel) (Eq. 4.9), or [`OracleActions`], which reads
//! the exact action off two states (the joint change, and the magnet switch from the magnet
//! flags). The **executor** ([`Executor`]) runs the plan's actions in a MuJoCo
//! [`Scene`](causarm_sim::Scene), magnet switches included, and **judges** the result
//! ([`Task`], [`Outcome`]). [`padding_tail`] measures Eq. 4.10 on a plan's padded end.
//!
//! Planners here are the baselines: [`StraightLine`] (the line from `s(0)` to `s(T)`; with one
//! step it is the IM applied to `[s(0), s(T)]`) and [`RecordedPlanner`] (an episode's own
//! states). The trajectory model's planner is an adapter of a few lines over the TM (it lives
//! with experiment 3, which owns the TM checkpoints): it calls the TM on `[s(0), s(T)]` and
//! returns [`Plan::new`] of its output, with `s(T)` appended if the TM leaves it out.
//!
//! # Design
//! * **Start.** [`Start::episode`] resets the scene with the episode's seed, which gives the
//!   recorded `s(0)` exactly (the data generator does the same; the routine's random stream is
//!   separate and not needed); [`Start::State`] restores any [`SceneState`](causarm_sim::SceneState).
//! * **Open loop** ([`Mode::OpenLoop`], Eq. 4.9): `a^(t) = AM[s^(t), s^(t+1)]` with
//!   `s^(0) = s(0)`, all computed up front from the plan (one batched model call), executed
//!   without looking.
//! * **Closed loop** ([`Mode::ClosedLoop`]): `a(t) = AM[s(t), s^(t+1)]` on the *observed* `s(t)`,
//!   so the shortfall of one step is made up by the next. With `replan_every: Some(k)` the planner
//!   is asked again at `t = k, 2k, ...` from the observed state (the request carries the step and
//!   the steps left, so a recorded plan continues where it was and a learned one starts afresh);
//!   the new plan replaces the rest of the old one, cut to the budget `max_steps`. The run ends when
//!   the plan (or the budget) is used up; then `settle_steps` hold steps (servo targets at the
//!   observed joints) let a released cube come to rest before the judgement.
//! * **Command mapping** ([`CommandMapping`]). An action's joint change is the change the data
//!   recorded as *achieved*; the position servos lag, so targets at `theta(t) + a` achieve only
//!   part of it (`Delta`). The default, `Learned`, is what a robot can run: a [`CommandModel`]
//!   fitted on recorded `a_*` / `cmd_*` columns gives the servo offset from the wanted change,
//!   the last achieved change and the last command, observing the simulator and nothing more
//!   ([`Scene::restores`](causarm_sim::Scene::restores) stays 0). `Scaled { gain }` is a fixed
//!   lead. `Track` finds on a snapshot of the true simulator the command that achieves `a` (a
//!   finite-difference Jacobian, then Newton steps with Broyden updates): it looks ahead in the
//!   world, which no robot can, and is kept as the upper bound. The rates of each mapping on
//!   recorded plans are measured by the `oracle_rates` example and reported by experiment 3.
//! * **Magnet.** `a_mgt > 0.5` switches the magnet on, `< -0.5` off ([`ExecConfig::magnet_threshold`]).
//! * **Success** ([`Task::judge`]): the moved cube (the one the goal displaces most) ends within
//!   2 cm ([`GOAL_TOLERANCE_M`]) of its position in `s(T)` with the magnet released; for a stack
//!   (the goal puts it on the other cube, [`on_top`]), it must also still rest on the other cube,
//!   all judged after the settle steps. An unstable simulation ends the run as a failure
//!   ([`Outcome::ended_early`]), not an error; bad input (a plan of another width, too long,
//!   with a NaN, a model of another layout, a goal that moves no cube) is a [`PlanError`].
//! * **Outcome.** Besides the verdict: the cube's error at the plan's end and after settling, the
//!   steps and replans, each step's error against the plan ([`StepError`]: effector, moved cube,
//!   joints), and the executed and planned states (for figures).
//!
//! # Example
//! The scripted routine's own episode, replayed through the executor with the exact actions:
//!
//! ```
//! use causarm_datagen::{PickAndPlace, Routine, run_episode};
//! use causarm_plan::{CommandEpisode, CommandModel, ExecConfig, Executor, Mode, OracleActions, RecordedPlanner, Start};
//! use causarm_sim::Scene;
//!
//! let routine = PickAndPlace::default();
//! let mut scene = Scene::new(routine.scene_config())?;
//! let run_seed = 0;
//! let layout = routine.layout();
//! // The servo-command model, fitted on a few recorded episodes (not the one executed).
//! let recorded: Vec<_> = (10..20).map(|i| run_episode(&routine, &mut scene, i, run_seed)).collect::<Result<_, _>>()?;
//! let commands = CommandModel::fit(&layout, recorded.iter().map(|r| CommandEpisode {
//!     states: &r.episode.states,
//!     actions: &r.episode.actions,
//!     commands: &r.episode.commands,
//! }))?;
//!
//! let index = 1;
//! let episode = run_episode(&routine, &mut scene, index, run_seed)?;
//! let planner = RecordedPlanner::new(layout.clone(), episode.episode.states)?;
//! let oracle = OracleActions::new(layout.clone())?;
//! let config = ExecConfig { mode: Mode::ClosedLoop { replan_every: None }, ..ExecConfig::default() };
//! let executor = Executor::with_command_model(layout, config, commands)?;
//! let restores = scene.restores();
//! let outcome = executor.execute(&mut scene, Start::episode(run_seed, index), planner.goal(), &planner, &oracle)?;
//! assert_eq!(scene.restores(), restores, "the learned mapping never looks ahead");
//! assert!(outcome.success, "{:?}", outcome.judgement);
//! assert!(outcome.judgement.cube_error_m < 0.02 && outcome.judgement.magnet_released);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod action;
mod command;
mod controller;
mod error;
mod execute;
mod goal;
mod judge;
mod padding;
mod planner;
mod rollout;
mod states;
mod track;

pub use action::{ActionModel, OracleActions};
pub use command::{CommandEpisode, CommandFit, CommandHistory, CommandModel};
pub use controller::{Controller, GoalPolicy};
pub use error::{PlanError, Result};
pub use execute::{CommandMapping, ExecConfig, Executor, Mode, Outcome, Start, StepError};
pub use goal::{GOAL_FEATURES, Goal, ResolvedGoal, Target, goal_features, sample_goal};
pub use judge::{GOAL_TOLERANCE_M, Judgement, Task, on_top};
pub use padding::{PaddingTail, padding_tail};
pub use planner::{Plan, PlanRequest, Planner, RecordedPlanner, StraightLine};
pub use rollout::Labelled;
