//! The plan crate's one error type.

use causarm_layout::LayoutError;
use causarm_models::ModelError;
use causarm_sim::SimError;

/// Everything that can go wrong when planning, turning a plan into actions or executing it. Each
/// message names the input at fault (plan, start, goal, action model), and the row and column
/// where a value is bad.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The layout lacks a group the planner needs (`joints`, the cubes' positions, ...).
    #[error("{0}")]
    Layout(#[from] LayoutError),
    /// A state vector of the wrong width (another layout).
    #[error("{what} has {got} values per state, the layout has {expected} ({layout})")]
    Width {
        /// Which input: `plan`, `start state`, `goal state`, ...
        what: String,
        /// The layout's state width.
        expected: usize,
        /// The width given.
        got: usize,
        /// The layout, summarised (group names and sizes).
        layout: String,
    },
    /// A buffer that is not a whole number of states.
    #[error("{what}: {values} values are not a whole number of {width}-value states")]
    Ragged {
        /// Which input.
        what: String,
        /// Values given.
        values: usize,
        /// The state width.
        width: usize,
    },
    /// A NaN or infinite value.
    #[error("{what}: row {row}, column `{column}` is {value}, not finite")]
    NonFinite {
        /// Which input: `plan`, `start state`, `action model output`, ...
        what: String,
        /// The row (a plan's row `i` is the planned state s(i + 1)).
        row: usize,
        /// The column's name in the layout.
        column: String,
        /// The value.
        value: f64,
    },
    /// A plan (or a length argument) whose number of steps does not fit.
    #[error("{what} has {got} steps: {reason}")]
    Length {
        /// Which input.
        what: String,
        /// Its number of steps.
        got: usize,
        /// What it had to be.
        reason: String,
    },
    /// The action model speaks another layout than the executor.
    #[error("the action model's layout is {found}, the executor's {expected}")]
    LayoutMismatch {
        /// The executor's layout, summarised.
        expected: String,
        /// The model's layout, summarised.
        found: String,
    },
    /// A config field is out of range.
    #[error("invalid config: {field}: {reason}")]
    Config {
        /// The field, e.g. `max_steps`.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The goal state names no task: no cube is displaced between the start and the goal.
    #[error("the goal is no task: {0}")]
    Goal(String),
    /// The inverse model cannot give actions (it is a pre-network, which predicts theta(t+1)).
    #[error("the inverse model is a {0} network; an action model must output a(t) (monolithic or base)")]
    ImKind(&'static str),
    /// The simulator refused a command or a state (not an unstable simulation: that is a failed
    /// [`Outcome`](crate::Outcome), not an error).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The inverse model refused its input.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// The crate's result type.
pub type Result<T, E = PlanError> = std::result::Result<T, E>;
