//! causarm-datagen: not yet built.
//!
//! This crate will hold: Exploration routines that make the arm explore and record state, action and next state (Algorithm 4.1 of the thesis): motor babbling, magnet pick / manoeuvre / drop, two-cube pick-and-place.
//!
//! It is a placeholder in the workspace so that the crate boundaries of `ARCHITECTURE.md` hold from
//! the start; its issue fills it.
#![deny(missing_docs)]
