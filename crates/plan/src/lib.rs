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
//!   part of it (in the scripted routine's data the commands were 2-3 times the achieved change).
//!   Measured with the oracle on 100 recorded episodes of each of run seeds 0 and 1 (the
//!   `oracle_rates` example; the routine itself placed all 200): `Delta` succeeds on none, open
//!   or closed loop (the magnet never comes within reach of the cube); `Scaled { gain: 2 }`, a
//!   fixed lead, on 94 and 97 closed loop and none open loop (open loop, every shortfall stays);
//!   `Track`, a tracking controller that finds on a snapshot the command achieving `a` (a
//!   Jacobian by finite differences, then Newton steps with Broyden updates), with 6 Newton
//!   steps on 95 and 92 open loop and 97 and 99 closed loop, at ~0.1 s per episode (with 2
//!   steps: 71 and 73 open loop, 97 and 97 closed). On experiment 3's quick test split
//!   (episodes 800 to 999 of seed 0, `oracle_rates -- 200 0 800`): 6 steps 184/200 open loop and
//!   196 closed, 2 steps 154 open and 196 closed, `Scaled { gain: 2 }` 192 closed; states rounded
//!   to `f32` as the datasets store them change none of these by more than one episode.
//!   `Track { newton_steps: 6 }` is the default. Its misses are steps where the servos saturate and the arm's velocity, which a
//!   joint-position plan does not fix, builds up.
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
//! use causarm_plan::{ExecConfig, Executor, Mode, OracleActions, RecordedPlanner, Start};
//! use causarm_sim::Scene;
//!
//! let routine = PickAndPlace::default();
//! let mut scene = Scene::new(routine.scene_config())?;
//! let (run_seed, index) = (0, 1);
//! let recorded = run_episode(&routine, &mut scene, index, run_seed)?;
//!
//! let layout = routine.layout();
//! let planner = RecordedPlanner::new(layout.clone(), recorded.episode.states)?;
//! let oracle = OracleActions::new(layout.clone())?;
//! let config = ExecConfig { mode: Mode::ClosedLoop { replan_every: None }, ..ExecConfig::default() };
//! let executor = Executor::new(layout, config)?;
//! let outcome = executor.execute(&mut scene, Start::episode(run_seed, index), planner.goal(), &planner, &oracle)?;
//! assert!(outcome.success, "{:?}", outcome.judgement);
//! assert!(outcome.judgement.cube_error_m < 0.02 && outcome.judgement.magnet_released);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod action;
mod error;
mod execute;
mod judge;
mod padding;
mod planner;
mod states;

pub use action::{ActionModel, OracleActions};
pub use error::{PlanError, Result};
pub use execute::{CommandMapping, ExecConfig, Executor, Mode, Outcome, Start, StepError};
pub use judge::{GOAL_TOLERANCE_M, Judgement, Task, on_top};
pub use padding::{PaddingTail, padding_tail};
pub use planner::{Plan, PlanRequest, Planner, RecordedPlanner, StraightLine};
