//! Timing the planners, action models and controllers that experiment 3 executes.

use causarm_layout::Layout;
use causarm_plan::{ActionModel, Controller, Plan, PlanRequest, Planner, ResolvedGoal};
use std::cell::Cell;
use std::time::Instant;

/// A planner, action model or controller that counts the time spent in it.
pub(super) struct Timed<'a, T: ?Sized> {
    inner: &'a T,
    /// Seconds spent in it so far.
    pub(super) spent_s: Cell<f64>,
}

impl<'a, T: ?Sized> Timed<'a, T> {
    pub(super) fn new(inner: &'a T) -> Self {
        Timed { inner, spent_s: Cell::new(0.0) }
    }

    fn time<R>(&self, f: impl FnOnce(&T) -> R) -> R {
        let t = Instant::now();
        let r = f(self.inner);
        self.spent_s.set(self.spent_s.get() + t.elapsed().as_secs_f64());
        r
    }
}

impl Planner for Timed<'_, dyn Planner + '_> {
    fn layout(&self) -> &Layout {
        self.inner.layout()
    }
    fn plan(&self, request: &PlanRequest<'_>) -> causarm_plan::Result<Plan> {
        self.time(|p| p.plan(request))
    }
}

impl ActionModel for Timed<'_, dyn ActionModel + '_> {
    fn layout(&self) -> &Layout {
        self.inner.layout()
    }
    fn actions(&self, states: &[f64], next_states: &[f64]) -> causarm_plan::Result<Vec<f64>> {
        self.time(|m| m.actions(states, next_states))
    }
}

impl Controller for Timed<'_, dyn Controller + '_> {
    fn layout(&self) -> &Layout {
        self.inner.layout()
    }
    fn act(&self, state: &[f64], goal: &ResolvedGoal) -> causarm_plan::Result<Vec<f64>> {
        self.time(|c| c.act(state, goal))
    }
    fn output(&self) -> causarm_models::PolicyOutput {
        self.inner.output()
    }
}
