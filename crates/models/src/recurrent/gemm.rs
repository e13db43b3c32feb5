//! A small blocked f32 matrix product for the fused recurrence, with an AVX-512 micro-kernel.
//!
//! `c (+)= a b` for a strided `a` (`m x k`, any row and column strides, so `a^T` costs nothing)
//! and a right-hand side packed into 32-column panels (`[panel][k][32]`, zero-padded): either
//! packed once and reused (the recurrent weight, multiplied 40 times per layer) or packed one
//! `KC`-deep block at a time while it is hot in L2 (the one-shot products over all steps).
//! Loops: `KC` blocks of the inner dimension outermost; then blocks of `MC` rows (the left-hand
//! rows stay in L2 across the panels, each panel's `KC x 32` block in L1 across the rows); then
//! an `MR x 32` register-blocked kernel (16 accumulators, the left-hand entries broadcast). Row
//! blocks are split over the rayon pool when the product is large enough; each output entry is
//! summed in the same order whatever the split, so results do not depend on the thread count.
//!
//! Each call names its [`Kernel`]: the AVX-512 one ([`Kernel::best`] where the CPU has it) or a
//! portable kernel over the same packed panels (AVX2 + FMA vectorised where present).

use crate::activation::with_simd;
use rayon::prelude::*;

/// Columns per packed panel (two AVX-512 registers).
pub(crate) const NR: usize = 32;
/// Rows per kernel call.
pub(crate) const MR: usize = 8;
/// Depth of one block of the inner dimension (a panel's block, 32 KB, stays in L1).
const KC: usize = 256;
/// Rows per L2 block of the left-hand side (and per parallel task; measured on the one-shot
/// products of a 2 x 200 step: 64 rows beat 192).
const MC: usize = 64;

/// Multiply-adds above which row blocks are split over threads.
const PARALLEL_MACS: usize = 1 << 22;

/// The micro-kernel a product runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// AVX-512F (only where the CPU has it: see [`Kernel::best`]).
    Avx512,
    /// Plain Rust, vectorised by the compiler (AVX2 + FMA where present).
    Portable,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub(crate) fn best() -> Kernel {
        if avx512_present() { Kernel::Avx512 } else { Kernel::Portable }
    }
}

/// Whether the AVX-512 kernel runs on this CPU.
fn avx512_present() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A strided `rows x cols` matrix: entry `(r, i)` is `data[r * rs + i * cs]` (bounds checked on
/// construction).
#[derive(Debug, Clone, Copy)]
pub(crate) struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> View<'a> {
    /// A view; panics unless every entry lies inside `data`.
    pub(crate) fn new(data: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> View<'a> {
        if rows > 0 && cols > 0 {
            assert!((rows - 1) * rs + (cols - 1) * cs < data.len(), "view out of bounds");
        }
        View { data, rows, cols, rs, cs }
    }

    /// A row-major `rows x cols` matrix.
    pub(crate) fn rows(data: &'a [f32], rows: usize, cols: usize) -> View<'a> {
        View::new(data, rows, cols, cols, 1)
    }

    /// The transpose of a row-major `cols x rows` matrix.
    pub(crate) fn transposed(data: &'a [f32], rows: usize, cols: usize) -> View<'a> {
        View::new(data, rows, cols, 1, rows)
    }

    #[inline(always)]
    fn at(&self, r: usize, i: usize) -> f32 {
        self.data[r * self.rs + i * self.cs]
    }
}

/// Packs rows `k0 .. k0 + kc` of `b` into panels `[panel][kc][NR]` (zero-padded) in `out`.
fn pack(b: View, k0: usize, kc: usize, out: &mut Vec<f32>) {
    let panels = b.cols.div_ceil(NR);
    // Every entry is written below (the padding with zeros), so stale values may stay for now.
    out.resize(panels * kc * NR, 0.0);
    for p in 0..panels {
        let cols = NR.min(b.cols - p * NR);
        let panel = &mut out[p * kc * NR..(p + 1) * kc * NR];
        if cols < NR {
            for i in 0..kc {
                panel[i * NR + cols..(i + 1) * NR].fill(0.0);
            }
        }
        if b.cs == 1 {
            // Rows of `b` are contiguous: copy each row's run of the panel.
            for i in 0..kc {
                let src = (k0 + i) * b.rs + p * NR;
                panel[i * NR..i * NR + cols].copy_from_slice(&b.data[src..src + cols]);
            }
        } else {
            // Columns are contiguous when `rs == 1` (a transposed matrix): read down each column.
            for j in 0..cols {
                let col = (p * NR + j) * b.cs;
                for i in 0..kc {
                    panel[i * NR + j] = b.data[col + (k0 + i) * b.rs];
                }
            }
        }
    }
}

/// A `k x n` right-hand side packed once into panels `[panel][k][NR]`.
#[derive(Debug, Clone)]
pub(crate) struct Packed {
    k: usize,
    n: usize,
    data: Vec<f32>,
}

impl Packed {
    /// Packs `b`.
    pub(crate) fn new(b: View) -> Packed {
        let mut data = super::pool::zeroed(b.cols.div_ceil(NR) * b.rows * NR);
        pack(b, 0, b.rows, &mut data);
        Packed { k: b.rows, n: b.cols, data }
    }
}

impl Drop for Packed {
    fn drop(&mut self) {
        super::pool::give(std::mem::take(&mut self.data));
    }
}

/// The right-hand side of [`gemm`].
#[derive(Debug, Clone, Copy)]
pub(crate) enum Rhs<'a> {
    /// Packed once (reused across calls).
    Packed(&'a Packed),
    /// Packed block by block inside the call.
    View(View<'a>),
}

impl Rhs<'_> {
    fn dims(&self) -> (usize, usize) {
        match self {
            Rhs::Packed(p) => (p.k, p.n),
            Rhs::View(v) => (v.rows, v.cols),
        }
    }
}

/// `c = a b`, or `c += a b` if `accumulate`, on `kernel` (the AVX-512 one only where present);
/// `c` row-major `m x n` (its first `m n` entries). `parallel`: whether large products may split
/// their rows over the rayon pool.
pub(crate) fn gemm(kernel: Kernel, a: View, b: Rhs, c: &mut [f32], accumulate: bool, parallel: bool) {
    let (m, k) = (a.rows, a.cols);
    let (kb, n) = b.dims();
    assert_eq!(k, kb, "inner dimensions differ");
    assert!(c.len() >= m * n, "output too small");
    let c = &mut c[..m * n];
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return;
    }
    // Checked here, not trusted: the AVX-512 kernel runs only on a CPU that has it.
    let avx = kernel == Kernel::Avx512 && avx512_present();
    let threads = rayon::current_num_threads();
    let split = parallel && threads > 1 && m * n * k >= PARALLEL_MACS && m > MR;
    let task_rows = if split { MC.min(m.div_ceil(threads).div_ceil(MR) * MR) } else { MC };
    let mut buf = match b {
        Rhs::View(v) => super::pool::zeroed(v.cols.div_ceil(NR) * KC.min(k) * NR),
        Rhs::Packed(_) => Vec::new(),
    };
    let mut k0 = 0;
    while k0 < k {
        let kc = KC.min(k - k0);
        // The packed block: panel p's `kc x NR` rows start at `p * stride * NR + offset * NR`.
        let (bp, stride, offset): (&[f32], usize, usize) = match b {
            Rhs::Packed(p) => (&p.data, p.k, k0),
            Rhs::View(v) => {
                pack(v, k0, kc, &mut buf);
                (&buf, kc, 0)
            }
        };
        let acc = accumulate || k0 > 0;
        let block = |(t, rows): (usize, &mut [f32])| {
            let m0 = t * task_rows;
            let nrows = rows.len() / n;
            let mut body = || {
                for p in 0..n.div_ceil(NR) {
                    let cols = NR.min(n - p * NR);
                    let start = (p * stride + offset) * NR;
                    let panel = &bp[start..start + kc * NR];
                    let mut r0 = 0;
                    while r0 < nrows {
                        let r = MR.min(nrows - r0);
                        let out = &mut rows[r0 * n + p * NR..];
                        micro(avx, r, a, m0 + r0, k0, kc, panel, out, n, cols, acc);
                        r0 += r;
                    }
                }
            };
            if avx { body() } else { with_simd(&mut body) }
        };
        if split {
            c.par_chunks_mut(task_rows * n).enumerate().for_each(block);
        } else {
            c.chunks_mut(task_rows * n).enumerate().for_each(block);
        }
        k0 += kc;
    }
    super::pool::give(buf);
}

/// One `r x cols` block (`r <= MR`, `cols <= NR`) of the output at `out` (row stride `ldc`):
/// rows `row0 ..` of `a`, inner indices `k0 .. k0 + kc`, against a packed `kc x NR` panel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn micro(
    avx: bool,
    r: usize,
    a: View,
    row0: usize,
    k0: usize,
    kc: usize,
    panel: &[f32],
    out: &mut [f32],
    ldc: usize,
    cols: usize,
    acc: bool,
) {
    assert!((1..=MR).contains(&r) && (1..=NR).contains(&cols) && panel.len() >= kc * NR);
    assert!(row0 + r <= a.rows && k0 + kc <= a.cols && out.len() >= (r - 1) * ldc + cols);
    if avx {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX-512 is present (`avx` is checked in `gemm`). The asserts above bound every access: `a`'s
        // rows `row0 .. row0 + r` and columns `k0 .. k0 + kc` lie in the view, whose entries lie in
        // its slice (checked by `View::new`); the panel holds `kc x NR` values; the output holds
        // `r` rows of `cols` values at stride `ldc`.
        unsafe {
            let ap = a.data.as_ptr().add(row0 * a.rs + k0 * a.cs);
            let (bp, cp) = (panel.as_ptr(), out.as_mut_ptr());
            let (rs, cs) = (a.rs, a.cs);
            macro_rules! go {
                ($($n:literal)*) => {
                    match (r, cols <= 16) {
                        $(($n, false) => avx512::kernel::<$n, false>(kc, ap, rs, cs, bp, cp, ldc, cols, acc),
                        ($n, true) => avx512::kernel::<$n, true>(kc, ap, rs, cs, bp, cp, ldc, cols, acc),)*
                        _ => unreachable!("1 to 8 rows"),
                    }
                };
            }
            go!(1 2 3 4 5 6 7 8);
            return;
        }
    }
    portable(r, a, row0, k0, kc, panel, out, ldc, cols, acc);
}

/// The portable kernel: the same block in plain Rust (vectorised by the compiler).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn portable(
    r: usize,
    a: View,
    row0: usize,
    k0: usize,
    kc: usize,
    panel: &[f32],
    out: &mut [f32],
    ldc: usize,
    cols: usize,
    acc: bool,
) {
    let mut sums = [[0.0f32; NR]; MR];
    for i in 0..kc {
        let bi: &[f32; NR] = panel[i * NR..(i + 1) * NR].try_into().expect("a panel row");
        for (q, s) in sums.iter_mut().enumerate().take(r) {
            let av = a.at(row0 + q, k0 + i);
            for (s, &b) in s.iter_mut().zip(bi) {
                *s += av * b;
            }
        }
    }
    for (q, s) in sums.iter().enumerate().take(r) {
        let row = &mut out[q * ldc..q * ldc + cols];
        if acc {
            for (o, &s) in row.iter_mut().zip(s) {
                *o += s;
            }
        } else {
            row.copy_from_slice(&s[..cols]);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// `R x 32` block: `c[q, j] (+)= sum_i a[q * rs + i * cs] b[i * 32 + j]` for `j < cols`
    /// (`HALF`: `cols <= 16`, only the first 16 columns are computed).
    ///
    /// # Safety
    /// AVX-512F must be present; `a` must hold the `R x k` strided entries, `b` `k` rows of 32
    /// values, and `c` `R` rows of `cols` values at stride `ldc`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn kernel<const R: usize, const HALF: bool>(
        k: usize,
        a: *const f32,
        rs: usize,
        cs: usize,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        acc: bool,
    ) {
        let mut c0 = [_mm512_setzero_ps(); R];
        let mut c1 = [_mm512_setzero_ps(); R];
        // SAFETY (whole body): the caller's contract bounds every pointer below.
        unsafe {
            if HALF {
                for i in 0..k {
                    let b0 = _mm512_loadu_ps(b.add(i * 32));
                    let ai = a.add(i * cs);
                    for (q, c) in c0.iter_mut().enumerate() {
                        *c = _mm512_fmadd_ps(_mm512_set1_ps(*ai.add(q * rs)), b0, *c);
                    }
                }
            } else {
                for i in 0..k {
                    let b0 = _mm512_loadu_ps(b.add(i * 32));
                    let b1 = _mm512_loadu_ps(b.add(i * 32 + 16));
                    let ai = a.add(i * cs);
                    for q in 0..R {
                        let av = _mm512_set1_ps(*ai.add(q * rs));
                        c0[q] = _mm512_fmadd_ps(av, b0, c0[q]);
                        c1[q] = _mm512_fmadd_ps(av, b1, c1[q]);
                    }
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
            for q in 0..R {
                let p = c.add(q * ldc);
                let (mut v0, mut v1) = (c0[q], c1[q]);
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

/// `[rows, cols]` row-major to `[cols, rows]`.
pub(crate) fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = v[r * cols + c];
        }
    }
    out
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

    fn check(kernel: Kernel) {
        let shapes = [
            (1, 1, 1),
            (3, 5, 7),
            (9, 17, 33),
            (64, 40, 100),
            (13, 3, 70),
            (10, 600, 40),
            (300, 530, 70),
            (400, 70, 90),
        ];
        for &(m, k, n) in &shapes {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 11) as f32 - 5.0) / 5.0).collect();
            let want = naive(&a, m, k, &b, n);
            let tol = 1e-5 * k as f32;
            let at = transpose(&a, m, k);
            let bt = transpose(&b, k, n);
            let packed = Packed::new(View::rows(&b, k, n));
            let packed_t = Packed::new(View::transposed(&bt, k, n));
            let cases: [(View, Rhs); 4] = [
                (View::rows(&a, m, k), Rhs::Packed(&packed)),
                (View::transposed(&at, m, k), Rhs::View(View::rows(&b, k, n))),
                (View::rows(&a, m, k), Rhs::View(View::transposed(&bt, k, n))),
                (View::transposed(&at, m, k), Rhs::Packed(&packed_t)),
            ];
            for (case, (av, bv)) in cases.into_iter().enumerate() {
                for parallel in [false, true] {
                    let mut got = vec![0.0f32; m * n];
                    gemm(kernel, av, bv, &mut got, false, parallel);
                    let d = want.iter().zip(&got).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
                    assert!(d < tol, "{m}x{k}x{n} case {case} parallel {parallel}: {d}");
                    // Accumulating adds the product once more.
                    gemm(kernel, av, bv, &mut got, true, parallel);
                    let d = want.iter().zip(&got).map(|(x, y)| (2.0 * x - y).abs()).fold(0.0f32, f32::max);
                    assert!(d < 2.0 * tol, "{m}x{k}x{n} case {case} accumulate: {d}");
                }
            }
        }
    }

    #[test]
    fn products_match_a_naive_loop() {
        check(Kernel::best());
        check(Kernel::Portable);
    }

    /// GFLOP/s of the products of a 2 x 200 LSTM step at batch 64, sequence 40 (`cargo test
    /// --release -p causarm-models --lib gemm -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn throughput() {
        let data = |n: usize| (0..n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect::<Vec<f32>>();
        let time = |name: &str, m: usize, k: usize, n: usize, reps: usize, f: &mut dyn FnMut()| {
            // On-CPU time of this thread (the machine is shared), best of 5 batches.
            let cpu = || {
                let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap_or_default();
                s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0) * 1e-9
            };
            f();
            let mut s = f64::INFINITY;
            for _ in 0..5 {
                let t = cpu();
                for _ in 0..reps {
                    f();
                }
                s = s.min((cpu() - t) / reps as f64);
            }
            println!(
                "{name:<40} {m} x {k} x {n}: {:.3} ms, {:.1} GFLOP/s",
                s * 1e3,
                2.0 * (m * k * n) as f64 / s / 1e9
            );
        };
        let (a, b) = (data(2560 * 800), data(2560 * 800));
        let w = Packed::new(View::rows(&b[..200 * 800], 200, 800));
        let wb = Packed::new(View::rows(&b[..800 * 200], 800, 200));
        let mut c = vec![0.0f32; 2560 * 800];
        time("per step fwd (packed, 32 rows)", 32, 200, 800, 200, &mut || {
            gemm(Kernel::best(), View::rows(&a, 32, 200), Rhs::Packed(&w), &mut c, true, false)
        });
        time("per step fwd (packed, 64 rows)", 64, 200, 800, 200, &mut || {
            gemm(Kernel::best(), View::rows(&a, 64, 200), Rhs::Packed(&w), &mut c, true, false)
        });
        let w2 = Packed::new(View::rows(&b[..200 * 256], 200, 256));
        time("per step fwd (packed, 32 rows, n 256)", 32, 200, 256, 500, &mut || {
            gemm(Kernel::best(), View::rows(&a, 32, 200), Rhs::Packed(&w2), &mut c, true, false)
        });
        time("per step bwd (packed, 32 rows)", 32, 800, 200, 200, &mut || {
            gemm(Kernel::best(), View::rows(&a, 32, 800), Rhs::Packed(&wb), &mut c, false, false)
        });
        // The whole-sequence products of a 2 x 200 LSTM step at batch 64, sequence 40: name, m, k, n,
        // and whether the left / right operand is read transposed.
        let products = [
            ("input projection", 2560, 200, 800, false, true),
            ("dW (a^T b)", 200, 2560, 800, true, false),
            ("dW other way (a^T b)", 800, 2560, 200, true, false),
            ("dW_ih layer 0 (a^T b)", 52, 2560, 800, true, false),
            ("dW_ih layer 0 other way", 800, 2560, 52, true, false),
            ("dX", 2560, 800, 200, false, false),
        ];
        fn view(x: &[f32], r: usize, c: usize, transposed: bool) -> View<'_> {
            if transposed { View::transposed(x, r, c) } else { View::rows(x, r, c) }
        }
        for (name, m, k, n, lhs_t, rhs_t) in products {
            time(name, m, k, n, 10, &mut || {
                gemm(Kernel::best(), view(&a, m, k, lhs_t), Rhs::View(view(&b, k, n, rhs_t)), &mut c, false, false)
            });
        }
    }

    #[test]
    fn the_portable_kernel_matches_the_avx512_one() {
        let (m, k, n) = (37, 300, 75);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 11) as f32 - 5.0) / 5.0).collect();
        let want = naive(&a, m, k, &b, n);
        let mut got = vec![0.0f32; m * n];
        // Straight through the portable kernel, block by block, as `gemm` calls it.
        let packed = Packed::new(View::rows(&b, k, n));
        for p in 0..n.div_ceil(NR) {
            let cols = NR.min(n - p * NR);
            let panel = &packed.data[p * k * NR..(p + 1) * k * NR];
            for r0 in (0..m).step_by(MR) {
                let r = MR.min(m - r0);
                portable(r, View::rows(&a, m, k), r0, 0, k, panel, &mut got[r0 * n + p * NR..], n, cols, false);
            }
        }
        let d = want.iter().zip(&got).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(d < 1e-3, "portable: {d}");
    }
}
