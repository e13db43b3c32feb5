//! A small f32 matrix product for the recurrence's per-step products, with an AVX-512 kernel.
//!
//! The recurrence multiplies a `[batch, K]` state by the same weight 40 times per layer, so the
//! weight is packed once into 32-column panels (`[panel][k][32]`, zero-padded) and each step
//! runs an 8 x 32 register-blocked kernel over them (16 accumulators, the state's entries
//! broadcast). The column panels are split over the rayon pool when the product is large
//! enough. Without AVX-512 (checked at run time) the products go to flex's own matmul.

use crate::activation::flex_from;
use burn::backend::Flex;
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use rayon::prelude::*;

/// Columns per packed panel (two AVX-512 registers).
const NR: usize = 32;
/// Rows per kernel call.
const MR: usize = 8;
/// Multiply-adds above which the panels are split over threads.
const PARALLEL_FLOPS: usize = 1 << 20;

/// Whether the AVX-512 kernel runs on this CPU.
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A `[k, n]` right-hand side packed into panels of [`NR`] columns.
#[derive(Debug, Clone)]
pub(crate) struct Packed {
    k: usize,
    n: usize,
    data: Vec<f32>,
}

impl Packed {
    /// Packs `b` with `b(i, j) = b[i * rs + j * cs]` (`rs`, `cs`: row and column strides).
    pub(crate) fn new(b: &[f32], k: usize, n: usize, rs: usize, cs: usize) -> Packed {
        let panels = n.div_ceil(NR);
        let mut data = vec![0.0f32; panels * k * NR];
        for p in 0..panels {
            let cols = NR.min(n - p * NR);
            let panel = &mut data[p * k * NR..(p + 1) * k * NR];
            for i in 0..k {
                let dst = &mut panel[i * NR..i * NR + cols];
                for (j, d) in dst.iter_mut().enumerate() {
                    *d = b[i * rs + (p * NR + j) * cs];
                }
            }
        }
        Packed { k, n, data }
    }
}

/// A raw output pointer shared by the threads, which write disjoint columns.
#[derive(Clone, Copy)]
struct Out(*mut f32);
// SAFETY: each thread writes its own column panels of the output; no two touch the same entry.
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

impl Out {
    /// The entry `offset` past the start (a method, so that closures capture the whole `Out`).
    ///
    /// # Safety
    /// `offset` must lie inside the output.
    unsafe fn at(&self, offset: usize) -> *mut f32 {
        // SAFETY: forwarded from the caller.
        unsafe { self.0.add(offset) }
    }
}

/// Depth of one block of the inner dimension (a packed right-hand panel's block stays in L1).
const KC: usize = 256;

/// `c = a b` (or `c += a b` if `accumulate`), `a(r, i) = a[r * rs + i * cs]` of `m x k`, `c`
/// row-major `m x n`. Needs [`available`]. `a` is first packed into [`MR`]-row panels
/// (`[row block][k][MR]`, zero-padded), so that the kernel reads both sides contiguously.
pub(crate) fn matmul(a: &[f32], m: usize, rs: usize, cs: usize, b: &Packed, c: &mut [f32], accumulate: bool) {
    let (k, n) = (b.k, b.n);
    assert!(available(), "the AVX-512 kernel needs AVX-512");
    assert!(c.len() >= m * n, "output too small");
    if m == 0 || n == 0 {
        return;
    }
    if k > 0 {
        assert!((m - 1) * rs + (k - 1) * cs < a.len(), "left-hand side too small");
    }
    let blocks = m.div_ceil(MR);
    let mut ap = vec![0.0f32; blocks * k * MR];
    for rb in 0..blocks {
        let rows = MR.min(m - rb * MR);
        let dst = &mut ap[rb * k * MR..(rb + 1) * k * MR];
        for i in 0..k {
            for r in 0..rows {
                dst[i * MR + r] = a[(rb * MR + r) * rs + i * cs];
            }
        }
    }
    let panels = n.div_ceil(NR);
    let out = Out(c.as_mut_ptr());
    let run = |p: usize| {
        let cols = NR.min(n - p * NR);
        let mut k0 = 0;
        loop {
            let kc = KC.min(k - k0);
            let acc = accumulate || k0 > 0;
            for rb in 0..blocks {
                let rows = MR.min(m - rb * MR);
                // SAFETY: AVX-512 is present (asserted); the packed panels hold `kc` rows from
                // `k0` on; the output rows rb * MR .. + rows, columns p * NR .. + cols lie inside
                // `c` (asserted) and belong to this column panel alone.
                unsafe {
                    let a_blk = ap.as_ptr().add(rb * k * MR + k0 * MR);
                    let b_blk = b.data.as_ptr().add(p * k * NR + k0 * NR);
                    let cp = out.at(rb * MR * n + p * NR);
                    kernel_dispatch(rows, kc, a_blk, b_blk, cp, n, cols, acc);
                }
            }
            k0 += kc;
            if k0 >= k {
                break;
            }
        }
    };
    if m * n * k >= PARALLEL_FLOPS && panels > 1 && rayon::current_num_threads() > 1 {
        (0..panels).into_par_iter().for_each(run);
    } else {
        (0..panels).for_each(run);
    }
}

#[allow(clippy::too_many_arguments)]
unsafe fn kernel_dispatch(
    rows: usize,
    k: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    acc: bool,
) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: forwarded from the caller.
    unsafe {
        match rows {
            8 => avx512::kernel::<8>(k, a, b, c, ldc, cols, acc),
            7 => avx512::kernel::<7>(k, a, b, c, ldc, cols, acc),
            6 => avx512::kernel::<6>(k, a, b, c, ldc, cols, acc),
            5 => avx512::kernel::<5>(k, a, b, c, ldc, cols, acc),
            4 => avx512::kernel::<4>(k, a, b, c, ldc, cols, acc),
            3 => avx512::kernel::<3>(k, a, b, c, ldc, cols, acc),
            2 => avx512::kernel::<2>(k, a, b, c, ldc, cols, acc),
            _ => avx512::kernel::<1>(k, a, b, c, ldc, cols, acc),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (rows, k, a, b, c, ldc, cols, acc);
        unreachable!("the AVX-512 kernel is x86-64 only");
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// `R x 32` block: `c[r, j] (+)= sum_i a[i * 8 + r] b[i * 32 + j]` for `j < cols`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn kernel<const R: usize>(
        k: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        acc: bool,
    ) {
        let mut c0 = [_mm512_setzero_ps(); R];
        let mut c1 = [_mm512_setzero_ps(); R];
        // SAFETY (whole body): the caller guarantees `a` holds k rows of 8 values, `b` k rows of
        // 32, and `c` covers R rows of `cols` values at `ldc`.
        unsafe {
            for i in 0..k {
                let b0 = _mm512_loadu_ps(b.add(i * 32));
                let b1 = _mm512_loadu_ps(b.add(i * 32 + 16));
                let ai = a.add(i * 8);
                for r in 0..R {
                    let av = _mm512_set1_ps(*ai.add(r));
                    c0[r] = _mm512_fmadd_ps(av, b0, c0[r]);
                    c1[r] = _mm512_fmadd_ps(av, b1, c1[r]);
                }
            }
            let m0: __mmask16 = if cols >= 16 { 0xffff } else { ((1u32 << cols) - 1) as u16 };
            let m1: __mmask16 = if cols >= 32 {
                0xffff
            } else if cols > 16 {
                ((1u32 << (cols - 16)) - 1) as u16
            } else {
                0
            };
            for r in 0..R {
                let p = c.add(r * ldc);
                let (mut v0, mut v1) = (c0[r], c1[r]);
                if acc {
                    v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, p));
                    v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, p.add(16)));
                }
                _mm512_mask_storeu_ps(p, m0, v0);
                _mm512_mask_storeu_ps(p.add(16), m1, v1);
            }
        }
    }
}

/// A right-hand side for the recurrence: packed for the AVX-512 kernel where it runs, else a
/// flex tensor for flex's matmul.
#[derive(Debug, Clone)]
pub(crate) enum Rhs {
    /// Packed panels.
    Packed(Packed),
    /// Flex's matmul.
    Flex(FlexTensor),
}

impl Rhs {
    /// `b` of `k x n` with strides `rs`, `cs` (its flex tensor `view` when flex multiplies).
    pub(crate) fn new(b: &[f32], k: usize, n: usize, rs: usize, cs: usize, view: impl FnOnce() -> FlexTensor) -> Rhs {
        if available() { Rhs::Packed(Packed::new(b, k, n, rs, cs)) } else { Rhs::Flex(view()) }
    }

    /// `a b` for a row-major `m x k` `a`, into `c` (row-major `m x n`).
    pub(crate) fn mul_into(&self, a: &[f32], m: usize, k: usize, c: &mut [f32]) {
        match self {
            Rhs::Packed(p) => matmul(a, m, k, 1, p, c, false),
            Rhs::Flex(b) => {
                let out = Flex::float_matmul(flex_from(a[..m * k].to_vec(), vec![m, k]), b.clone());
                c[..out_len(&out)].copy_from_slice(&crate::activation::flex_values(&out));
            }
        }
    }
}

fn out_len(t: &FlexTensor) -> usize {
    t.layout().shape().iter().product()
}

/// `a^T b` for row-major `a` (`rows x m`) and `b` (`rows x n`): `m x n`, row-major.
pub(crate) fn matmul_tn(a: &[f32], rows: usize, m: usize, b: &[f32], n: usize) -> Vec<f32> {
    let mut c = vec![0.0f32; m * n];
    if available() {
        let packed = Packed::new(b, rows, n, n, 1);
        matmul(a, m, 1, m, &packed, &mut c, false);
    } else {
        let at = flex_from(a[..rows * m].to_vec(), vec![rows, m]).transpose(0, 1);
        let out = Flex::float_matmul(at, flex_from(b[..rows * n].to_vec(), vec![rows, n]));
        c.copy_from_slice(&crate::activation::flex_values(&out));
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], m: usize, k: usize, b: &[f32], n: usize) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for r in 0..m {
            for j in 0..n {
                c[r * n + j] = (0..k).map(|i| a[r * k + i] * b[i * n + j]).sum();
            }
        }
        c
    }

    #[test]
    fn products_match_a_naive_loop() {
        for &(m, k, n) in &[(1, 1, 1), (3, 5, 7), (9, 17, 33), (64, 40, 100), (13, 3, 70), (10, 600, 40)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 11) as f32 - 5.0) / 5.0).collect();
            let want = naive(&a, m, k, &b, n);
            let mut got = vec![0.0f32; m * n];
            Rhs::new(&b, k, n, n, 1, || flex_from(b.clone(), vec![k, n])).mul_into(&a, m, k, &mut got);
            let d = want.iter().zip(&got).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(d < 1e-4, "{m}x{k}x{n}: {d}");
            // a^T b with a stored as `k x m`.
            let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
            let got = matmul_tn(&at, k, m, &b, n);
            let d = want.iter().zip(&got).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            assert!(d < 1e-4, "tn {m}x{k}x{n}: {d}");
        }
    }
}
