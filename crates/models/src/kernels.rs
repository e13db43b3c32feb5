//! The crate's own numeric kernels, shared by the dense nets (`net.rs`) and the fused recurrent
//! layers (`recurrent/`): the blocked matrix product [`gemm`] (AVX-512 or portable, rounding alike,
//! never reordering a sum) and the [`pool`] of reused f32 buffers its callers draw on.

pub(crate) mod gemm;
pub(crate) mod pool;
