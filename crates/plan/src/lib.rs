//! causarm-plan: not yet built.
//!
//! This crate will hold: Planning: trajectory-model plans turned into actions by the inverse model and executed closed-loop in the simulator.
//!
//! It is a placeholder in the workspace so that the crate boundaries of `ARCHITECTURE.md` hold from
//! the start; its issue fills it.
#![deny(missing_docs)]
