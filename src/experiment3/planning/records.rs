//! What experiment 3's planning works with and records: the trajectory model as a planner, the
//! planners and run modes a job is named by, and the runs, paths and padding records it saves.

use causarm_dataset::Matrix;
use causarm_layout::Layout;
use causarm_models::TrajectoryModel;
use causarm_plan::{CommandMapping, Plan, PlanError, PlanRequest, Planner};
use serde::{Deserialize, Serialize};

/// A trajectory model as a planner: `[s, s(T)] -> s^(1..L)` from the state it is asked from (the
/// recorded `s(0)`, or an observed state when replanning). Its plan keeps all `L` steps: the
/// planner is not told `T`, so the edge-padded tail is executed too (Eq. 4.10 says its actions
/// should be ~0).
pub struct TmPlanner<'a> {
    tm: &'a TrajectoryModel,
}

impl<'a> TmPlanner<'a> {
    /// The planner of a trained trajectory model.
    pub fn new(tm: &'a TrajectoryModel) -> Self {
        TmPlanner { tm }
    }
}

impl std::fmt::Debug for TmPlanner<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TmPlanner").field("steps", &self.tm.steps()).finish_non_exhaustive()
    }
}

impl Planner for TmPlanner<'_> {
    fn layout(&self) -> &Layout {
        self.tm.layout()
    }

    fn plan(&self, request: &PlanRequest<'_>) -> causarm_plan::Result<Plan> {
        let row = |what: &'static str, v: &[f64]| {
            Matrix::new(1, v.len(), v.iter().map(|&x| x as f32).collect())
                .map_err(|e| PlanError::Config { field: what, reason: e.to_string() })
        };
        let mut plans = self.tm.predict(&row("start state", request.start)?, &row("goal state", request.goal)?)?;
        let plan = plans.pop().expect("one plan per start");
        Plan::new(self.tm.layout(), plan.as_slice().iter().map(|&x| f64::from(x)).collect())
    }
}

/// How a job runs its plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(in crate::experiment3) enum RunMode {
    /// Eq. 4.9 up front, executed blind.
    Open,
    /// Each action from the observed state and the next planned state.
    Closed,
    /// Closed loop, replanning from the observed state every `models.plan.replan_every` steps.
    Replan,
}

impl RunMode {
    pub(in crate::experiment3) fn name(self) -> &'static str {
        match self {
            RunMode::Open => "open",
            RunMode::Closed => "closed",
            RunMode::Replan => "replan",
        }
    }
}

/// Where a job's plans come from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(in crate::experiment3) enum PlannerKind {
    /// A trajectory model (a job of [`super::tm`], by name).
    Tm(String),
    /// The episode's own recorded states, with exact actions: the executor's ceiling.
    RecordedOracle,
    /// The episode's own recorded states, with the IM.
    Recorded,
    /// `L` states on the straight line from `s(0)` to `s(T)`.
    StraightLine,
    /// The IM applied to `[s(0), s(T)]` as one step.
    OneStep,
    /// The recorded states with exact actions through the `Track` mapping, which tries each step
    /// on a snapshot of the simulator: the upper bound no robot reaches.
    RecordedOracleTrack,
    /// The goal-conditioned policy toward the recorded goal (made partial: the moved cube's
    /// place only).
    Policy,
    /// The goal-conditioned policy toward fresh goals, from fresh starts.
    PolicyFresh,
}

impl PlannerKind {
    pub(in crate::experiment3) fn name(&self) -> String {
        match self {
            PlannerKind::Tm(name) => format!("tm_{name}"),
            PlannerKind::RecordedOracle => "recorded_oracle".into(),
            PlannerKind::Recorded => "recorded".into(),
            PlannerKind::StraightLine => "straight_line".into(),
            PlannerKind::OneStep => "one_step".into(),
            PlannerKind::RecordedOracleTrack => "recorded_oracle_track".into(),
            PlannerKind::Policy => "policy".into(),
            PlannerKind::PolicyFresh => "policy_fresh".into(),
        }
    }

    /// The command mapping its runs use: the config's, but `Track` for the upper bound.
    pub(in crate::experiment3) fn mapping(&self, configured: CommandMapping) -> CommandMapping {
        match self {
            PlannerKind::RecordedOracleTrack => CommandMapping::Track { newton_steps: 6 },
            _ => configured,
        }
    }

    /// Whether it acts from the observed state toward the goal, with no planned states.
    pub(in crate::experiment3) fn is_policy(&self) -> bool {
        matches!(self, PlannerKind::Policy | PlannerKind::PolicyFresh)
    }
}

/// One executed test episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(in crate::experiment3) struct EpisodeRun {
    pub(in crate::experiment3) episode: u64,
    /// Its recorded steps `T`.
    pub(in crate::experiment3) length: usize,
    pub(in crate::experiment3) success: bool,
    pub(in crate::experiment3) stacking: bool,
    /// The moved cube's distance from its goal at the end (m).
    pub(in crate::experiment3) cube_error_m: f64,
    /// Plan steps executed.
    pub(in crate::experiment3) steps: usize,
    /// Mean over the executed steps of the effector's and the moved cube's distance from the
    /// planned state aimed at (m).
    /// `None` for a policy, which plans no states.
    pub(in crate::experiment3) effector_step_error_m: Option<f64>,
    pub(in crate::experiment3) cube_step_error_m: Option<f64>,
    pub(in crate::experiment3) ended_early: bool,
}

/// The planned and executed paths of one episode, for the figures: `[x, y, z]` rows.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(in crate::experiment3) struct Paths {
    pub(in crate::experiment3) episode: u64,
    pub(in crate::experiment3) planned_effector: Vec<[f64; 3]>,
    pub(in crate::experiment3) executed_effector: Vec<[f64; 3]>,
    pub(in crate::experiment3) planned_cube: Vec<[f64; 3]>,
    pub(in crate::experiment3) executed_cube: Vec<[f64; 3]>,
    pub(in crate::experiment3) goal: [f64; 3],
}

/// A job: one planner in one mode over the executed test episodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(in crate::experiment3) struct PlanRun {
    pub(in crate::experiment3) planner: PlannerKind,
    pub(in crate::experiment3) mode: RunMode,
    pub(in crate::experiment3) episodes: Vec<EpisodeRun>,
    /// The paths of the first `models.plan.figure_episodes` episodes (trajectory models only).
    pub(in crate::experiment3) paths: Vec<Paths>,
    pub(in crate::experiment3) wall_s: f64,
    /// The command mapping's name ([`CommandMapping::name`]).
    #[serde(default)]
    pub(in crate::experiment3) mapping: String,
    /// Seconds spent in the planner or policy (not the simulator), and the steps executed.
    #[serde(default)]
    pub(in crate::experiment3) plan_s: f64,
    #[serde(default)]
    pub(in crate::experiment3) executed_steps: usize,
}

impl PlanRun {
    pub(in crate::experiment3) fn success_rate(&self) -> f64 {
        self.episodes.iter().filter(|e| e.success).count() as f64 / self.episodes.len().max(1) as f64
    }

    /// Planning time per executed step (ms).
    pub(in crate::experiment3) fn plan_ms_per_step(&self) -> f64 {
        1e3 * self.plan_s / self.executed_steps.max(1) as f64
    }
}

/// Eq. 4.10 measured on a trajectory model's plans for every test episode: the IM's actions on
/// the padded tail against those on the true steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(in crate::experiment3) struct PaddingRecord {
    pub(in crate::experiment3) tm: String,
    /// Test episodes with a padded tail (`T < L`).
    pub(in crate::experiment3) episodes: usize,
    /// Mean over those episodes of the mean `||a||_2` (joints and magnet) on the tail.
    pub(in crate::experiment3) tail_norm: f64,
    /// The same for the joint changes alone (rad).
    pub(in crate::experiment3) tail_joint_norm: f64,
    /// Largest `||a||_2` on any tail step.
    pub(in crate::experiment3) tail_max_norm: f64,
    /// Mean joint-change norm of the IM's actions on the plans' true steps (rad), for scale.
    pub(in crate::experiment3) true_joint_norm: f64,
}

/// The planning stage's results (`models/plans.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(in crate::experiment3) struct PlanResults {
    /// The test episodes executed (ids).
    pub(in crate::experiment3) executed: Vec<u64>,
    pub(in crate::experiment3) runs: Vec<PlanRun>,
    pub(in crate::experiment3) padding: Vec<PaddingRecord>,
    /// The recorded joint actions' mean norm per step on the test episodes (rad), for scale.
    pub(in crate::experiment3) data_joint_norm: f64,
    /// The scripted routine's own placement success over the run (datagen's `summary.json`).
    pub(in crate::experiment3) routine_success: Option<f64>,
    pub(in crate::experiment3) wall_s: f64,
}
