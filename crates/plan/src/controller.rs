//! Controllers: the action straight from the observed state and the goal, `a(t) = pi(s(t), g)`,
//! with no planned states in between (a goal-conditioned policy).

use crate::error::{PlanError, Result};
use crate::goal::{GOAL_FEATURES, ResolvedGoal, goal_features};
use crate::states::check_state;
use causarm_dataset::Matrix;
use causarm_layout::Layout;
use causarm_models::{Policy, PolicyOutput};

/// Anything that acts from the observed state toward a resolved goal.
pub trait Controller {
    /// The layout of the states it reads and the actions it gives.
    fn layout(&self) -> &Layout;

    /// `a(t)` (a row of the layout's actions, or of commands in the joints' place: see
    /// [`Controller::output`]) in `state` toward `goal`.
    fn act(&self, state: &[f64], goal: &ResolvedGoal) -> Result<Vec<f64>>;

    /// What its rows are: actions, which the executor maps to servo commands by its
    /// [`CommandMapping`](crate::CommandMapping), or the commands themselves, sent as they are.
    fn output(&self) -> PolicyOutput;
}

/// A trained [`Policy`] whose goal features are [`goal_features`] ([`GOAL_FEATURES`]).
#[derive(Debug, Clone, Copy)]
pub struct GoalPolicy<'a> {
    policy: &'a Policy,
}

impl<'a> GoalPolicy<'a> {
    /// The controller of `policy`, which must read exactly [`GOAL_FEATURES`].
    pub fn new(policy: &'a Policy) -> Result<Self> {
        if policy.goal_columns().iter().map(String::as_str).ne(GOAL_FEATURES) {
            return Err(PlanError::Config {
                field: "policy",
                reason: format!("its goal features are {:?}, not those of goal_features", policy.goal_columns()),
            });
        }
        Ok(GoalPolicy { policy })
    }
}

impl Controller for GoalPolicy<'_> {
    fn layout(&self) -> &Layout {
        self.policy.layout()
    }

    fn output(&self) -> PolicyOutput {
        self.policy.output()
    }

    fn act(&self, state: &[f64], goal: &ResolvedGoal) -> Result<Vec<f64>> {
        let layout = self.policy.layout();
        check_state(layout, "state", state)?;
        let g = goal_features(layout, state, goal)?;
        let row = |v: &[f64]| Matrix::new(1, v.len(), v.iter().map(|&x| x as f32).collect());
        let s = row(state).map_err(|e| PlanError::Config { field: "state", reason: e.to_string() })?;
        let g = row(&g).map_err(|e| PlanError::Config { field: "goal", reason: e.to_string() })?;
        let a = self.policy.predict(&s, &g)?;
        Ok(a.as_slice().iter().map(|&x| f64::from(x)).collect())
    }
}
