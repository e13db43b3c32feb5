//! Plans and planners: from a start state and a goal state, the planned states in between.

use crate::error::{PlanError, Result};
use crate::states::{check_rows, check_state};
use causarm_layout::{Layout, feature_error};
use serde::{Deserialize, Serialize};

/// Planned states `s^(1), ..., s^(L)` (row-major, `L x state_dim`), every value finite: the
/// executor aims at `s^(t+1)` from step `t`'s state. Its last state is where the plan ends; a
/// planner whose model leaves the goal out (Eq. 4.8's `s(1..T-1)`) appends `s(T)` itself
/// (Eq. 4.9's `s^(T) = s(T)`), so that the last action is aimed at the goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    states: Vec<f64>,
    width: usize,
}

impl Plan {
    /// A plan of `layout`'s states: at least one, a whole number of them, all finite (a NaN is an
    /// error naming its row and column).
    pub fn new(layout: &Layout, states: Vec<f64>) -> Result<Self> {
        check_rows(layout, "plan", &states)?;
        Ok(Plan { states, width: layout.state_dim() })
    }

    /// Number of planned states `L` (the steps the plan takes).
    pub fn len(&self) -> usize {
        self.states.len() / self.width
    }

    /// Always false: a plan has at least one state.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Values per state.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The planned state `s^(i + 1)` (row `i`).
    pub fn state(&self, i: usize) -> &[f64] {
        &self.states[i * self.width..(i + 1) * self.width]
    }

    /// All planned states, row-major.
    pub fn states(&self) -> &[f64] {
        &self.states
    }

    /// The plan cut to its first `len` states (all of it when shorter).
    pub fn truncated(mut self, len: usize) -> Self {
        self.states.truncate(len.max(1) * self.width);
        self
    }
}

/// What a planner is asked: the way from `start` to `goal`.
#[derive(Debug, Clone, Copy)]
pub struct PlanRequest<'a> {
    /// The state to plan from: `s(0)`, or the observed state at step `step` when replanning.
    pub start: &'a [f64],
    /// The goal state `s(T)`.
    pub goal: &'a [f64],
    /// Steps already executed (0 for the first plan).
    pub step: usize,
    /// Steps left in the executor's budget; a longer plan is cut to this when replanning and is
    /// an error at step 0.
    pub remaining: usize,
}

/// A planner: from `s(0)` (or an observed state) and the goal `s(T)`, the planned states
/// `s^(1..L)`. The trajectory model is one (its adapter lives beside the experiment, which owns
/// the TM's checkpoint); [`StraightLine`] and [`RecordedPlanner`] are the baselines.
pub trait Planner {
    /// The layout of the states it plans.
    fn layout(&self) -> &Layout;

    /// The plan for `request`.
    fn plan(&self, request: &PlanRequest<'_>) -> Result<Plan>;
}

/// Checks a request's start and goal against `layout`.
pub(crate) fn check_request(layout: &Layout, request: &PlanRequest<'_>) -> Result<()> {
    check_state(layout, "start state", request.start)?;
    check_state(layout, "goal state", request.goal)
}

/// The trivial baseline: `steps` states on the straight line from the start to the goal,
/// `s^(i) = s(0) + (i / steps) (s(T) - s(0))` for `i = 1..=steps`, every column alike (angles
/// along their wrapped difference; the magnet flag too, so that it crosses 0.5 half-way). With
/// `steps = 1` it is the inverse model applied to `[s(0), s(T)]` as one step. It knows nothing of
/// grasping: it is the floor a learned planner must beat.
#[derive(Debug, Clone)]
pub struct StraightLine {
    layout: Layout,
    steps: usize,
}

impl StraightLine {
    /// A straight-line planner of `steps` (>= 1) states.
    pub fn new(layout: Layout, steps: usize) -> Result<Self> {
        if steps == 0 {
            return Err(PlanError::Config { field: "steps", reason: "a straight line needs at least one step".into() });
        }
        Ok(StraightLine { layout, steps })
    }
}

impl Planner for StraightLine {
    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn plan(&self, request: &PlanRequest<'_>) -> Result<Plan> {
        check_request(&self.layout, request)?;
        let kinds = self.layout.state_kinds();
        let delta: Vec<f64> = kinds
            .iter()
            .zip(request.goal.iter().zip(request.start))
            .map(|(&k, (&g, &s))| feature_error(k, g, s))
            .collect();
        let steps = self.steps.min(request.remaining.max(1));
        let mut states = Vec::with_capacity(steps * delta.len());
        for i in 1..=steps {
            let f = i as f64 / steps as f64;
            states.extend(request.start.iter().zip(&delta).map(|(s, d)| s + f * d));
        }
        Plan::new(&self.layout, states)
    }
}

/// An episode's own recorded states `s(0..T)` as the plan: the first plan is `s(1..T)`, a
/// replan at step `t` the rest, `s(t+1..T)` (whatever state was observed). With
/// [`OracleActions`](crate::OracleActions) it checks the executor; with an inverse model it
/// measures the IM alone, on a perfect plan.
#[derive(Debug, Clone)]
pub struct RecordedPlanner {
    layout: Layout,
    states: Vec<f64>,
}

impl RecordedPlanner {
    /// The planner of the recorded states `s(0..T)` (row-major, at least two).
    pub fn new(layout: Layout, states: Vec<f64>) -> Result<Self> {
        let rows = check_rows(&layout, "recorded states", &states)?;
        if rows < 2 {
            return Err(PlanError::Length {
                what: "recorded states".into(),
                got: rows.saturating_sub(1),
                reason: "an episode needs a start and at least one more state".into(),
            });
        }
        Ok(RecordedPlanner { layout, states })
    }

    /// Number of recorded steps `T`.
    pub fn steps(&self) -> usize {
        self.states.len() / self.layout.state_dim() - 1
    }

    /// The recorded start state `s(0)`.
    pub fn start(&self) -> &[f64] {
        &self.states[..self.layout.state_dim()]
    }

    /// The recorded goal state `s(T)`.
    pub fn goal(&self) -> &[f64] {
        &self.states[self.states.len() - self.layout.state_dim()..]
    }
}

impl Planner for RecordedPlanner {
    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn plan(&self, request: &PlanRequest<'_>) -> Result<Plan> {
        check_request(&self.layout, request)?;
        let steps = self.steps();
        if request.step >= steps {
            return Err(PlanError::Length {
                what: "replan request".into(),
                got: request.step,
                reason: format!("the recorded episode has only {steps} steps"),
            });
        }
        let sd = self.layout.state_dim();
        Plan::new(&self.layout, self.states[(request.step + 1) * sd..].to_vec())
    }
}
