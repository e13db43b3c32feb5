//! causarm-plan: plans turned into actions and executed in the simulator (thesis Section 4.4).
//!
//! placeholder doc, replaced below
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
