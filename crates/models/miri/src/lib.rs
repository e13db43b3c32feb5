//! `crates/models/src/kernels/gemm.rs` and its tests compiled alone, for Miri (see
//! `Cargo.toml`): the tests write every panel width into exactly sized outputs, so a pointer
//! formed or an entry touched past an output's end is undefined behaviour Miri reports.
#![allow(dead_code)]

/// `gemm.rs`'s `crate::activation::with_simd`: target-feature dispatch changes no value, and Miri
/// interprets the body as it is.
mod activation {
    pub(crate) fn with_simd<R>(body: impl FnOnce() -> R) -> R {
        body()
    }
}

// At the crate root, as `gemm`'s `super::pool` needs.
#[path = "../../src/kernels/gemm.rs"]
mod gemm;
#[path = "../../src/kernels/pool.rs"]
mod pool;
