//! Unit tests of the trajectory model's internals.
