//! causarm-models: not yet built.
//!
//! This crate will hold: The Burn models: the multi-head forward model, the inverse models, mental simulation, and the recurrent trajectory model.
//!
//! It is a placeholder in the workspace so that the crate boundaries of `ARCHITECTURE.md` hold from
//! the start; its issue fills it.
#![deny(missing_docs)]
