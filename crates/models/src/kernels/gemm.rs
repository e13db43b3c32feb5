//! A small blocked f32 matrix product for the fused recurrence and the dense layers, with an
//! AVX-512 micro-kernel.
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
//! portable kernel over the same packed panels (AVX2 + FMA intrinsics where present, plain Rust
//! elsewhere). The two
//! round alike, bit for bit: both sum each output in the same order by fused multiply-adds, so
//! results do not depend on which one the CPU runs either.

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
    /// AVX2 + FMA intrinsics where the CPU has them, plain Rust elsewhere, rounding as
    /// [`Kernel::Avx512`] does.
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
        // SAFETY: AVX-512F is present (`avx` is checked against the CPU in `gemm`). The asserts
        // above give the kernel's contract: `a`'s rows `row0 .. row0 + r` and columns
        // `k0 .. k0 + kc` lie in the view, whose entries lie in its slice (checked by
        // `View::new`), so `ap` and every `ap + q rs + i cs` are in bounds; the panel holds
        // `kc x NR` values; `out` holds `(r - 1) ldc + cols` values; `1 <= cols <= NR` and the
        // match below picks `HALF` exactly when `cols <= 16`.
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

/// The portable kernel: the same block rounded as the AVX-512 kernel rounds, bit for bit: each
/// output's sum starts at zero and takes the products `a[q, i] b[i, j]` in the order
/// `i = 0, 1, ..` by one fused multiply-add each; only then, when `acc`, is the old output
/// added, one more rounding.
///
/// On x86-64 with AVX2 and FMA it runs [`avx2::block`], register-blocked intrinsics with
/// hardware fused multiply-adds; elsewhere the plain Rust of [`portable_body`]
/// ([`f32::mul_add`]: the library's correctly rounded `fmaf` where the target has no FMA, the
/// same bits, far slower).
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
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above). The caller (`micro`) has
            // asserted the block's bounds: rows `row0 .. row0 + r` and columns `k0 .. k0 + kc` of
            // `a` lie in the view (whose entries lie in its slice, checked by `View::new`), the
            // panel holds `kc x NR` values, `out` holds `(r - 1) ldc + cols` values, and
            // `1 <= r <= MR`, `1 <= cols <= NR`.
            unsafe {
                let ap = a.data.as_ptr().add(row0 * a.rs + k0 * a.cs);
                avx2::block(r, kc, ap, a.rs, a.cs, panel.as_ptr(), out.as_mut_ptr(), ldc, cols, acc);
            }
            return;
        }
    }
    portable_body(r, a, row0, k0, kc, panel, out, ldc, cols, acc);
}

/// The portable kernel's arithmetic (see [`portable`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn portable_body(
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
                *s = av.mul_add(b, *s);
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
mod avx2 {
    use super::NR;
    use std::arch::x86_64::*;

    /// An `r x cols` block (`1 <= r <= MR`, `1 <= cols <= NR`) of the output: in 16-column
    /// halves of the panel, rows four at a time ([`rows`]), each output summed from zero by
    /// fused multiply-adds in the order `i = 0, 1, ..` as the AVX-512 kernel sums it.
    ///
    /// # Safety
    /// AVX2 and FMA must be present; `a` must point to the `r x k` strided entries
    /// `a[q * rs + i * cs]` of one allocation, `b` to `k` rows of `NR` values, and `c` to `r`
    /// rows of `cols` values at stride `ldc` (`(r - 1) * ldc + cols` writable entries; nothing
    /// past them is touched, nor any pointer formed past them).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn block(
        r: usize,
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
        for h in (0..cols).step_by(16) {
            let w = (cols - h).min(16);
            for q0 in (0..r).step_by(4) {
                // SAFETY: row `q0 < r` of `a` starts `q0 rs` entries in, and row `q0` of the
                // output `q0 ldc` entries in; column `h < cols` of the panel and of the output
                // row lie inside them (`h < cols <= NR`). The rows and columns passed on are
                // the caller's, cut to this group and half.
                unsafe {
                    let (ap, bp, cp) = (a.add(q0 * rs), b.add(h), c.add(q0 * ldc + h));
                    match r - q0 {
                        1 => rows::<1>(k, ap, rs, cs, bp, cp, ldc, w, acc),
                        2 => rows::<2>(k, ap, rs, cs, bp, cp, ldc, w, acc),
                        3 => rows::<3>(k, ap, rs, cs, bp, cp, ldc, w, acc),
                        _ => rows::<4>(k, ap, rs, cs, bp, cp, ldc, w, acc),
                    }
                }
            }
        }
    }

    /// The lanes `0 .. n` of eight (`n <= 8`) as a mask vector.
    #[target_feature(enable = "avx2")]
    fn lanes(n: usize) -> __m256i {
        let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), idx)
    }

    /// `R x w` outputs (`1 <= w <= 16`): `c[q, j] (+)= sum_i a[q * rs + i * cs] b[i * NR + j]`.
    ///
    /// # Safety
    /// As [`block`], for `R` rows of `a` and of `c`, the panel's columns `0 .. w` at `b` (rows of
    /// stride `NR`) and `w` values of each output row.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rows<const R: usize>(
        k: usize,
        a: *const f32,
        rs: usize,
        cs: usize,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        w: usize,
        acc: bool,
    ) {
        let mut c0 = [_mm256_setzero_ps(); R];
        let mut c1 = [_mm256_setzero_ps(); R];
        for i in 0..k {
            // SAFETY: `i < k`: the panel's row `i` holds `NR >= 16` values from `b`'s column on
            // (the caller passes at most the panel's last 16 columns), and `a[q rs + i cs]`,
            // `q < R`, are entries of the block.
            unsafe {
                let b0 = _mm256_loadu_ps(b.add(i * NR));
                let b1 = _mm256_loadu_ps(b.add(i * NR + 8));
                let ai = a.add(i * cs);
                for q in 0..R {
                    let av = _mm256_broadcast_ss(&*ai.add(q * rs));
                    c0[q] = _mm256_fmadd_ps(av, b0, c0[q]);
                    c1[q] = _mm256_fmadd_ps(av, b1, c1[q]);
                }
            }
        }
        let m0 = lanes(w.min(8));
        for q in 0..R {
            // SAFETY: row `q < R` of the output starts `q ldc` entries in; the masked load and
            // store touch only its first `min(w, 8)` entries, which are in it.
            let p = unsafe { c.add(q * ldc) };
            let mut v0 = c0[q];
            if acc {
                // SAFETY: as for the store below.
                v0 = _mm256_add_ps(v0, unsafe { _mm256_maskload_ps(p, m0) });
            }
            // SAFETY: the lanes on in `m0`, `p[..min(w, 8)]`, lie in row `q`.
            unsafe { _mm256_maskstore_ps(p, m0, v0) };
            if w > 8 {
                // Formed only where `w > 8`, so `p + 8` lies inside row `q`.
                // SAFETY: the lanes on in `m1`, `p[8..w]`, are the rest of the row.
                unsafe {
                    let m1 = lanes(w - 8);
                    let p1 = p.add(8);
                    let mut v1 = c1[q];
                    if acc {
                        v1 = _mm256_add_ps(v1, _mm256_maskload_ps(p1, m1));
                    }
                    _mm256_maskstore_ps(p1, m1, v1);
                }
            }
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
    /// AVX-512F must be present; `1 <= cols <= 32` and `HALF == (cols <= 16)`; `a` must point to
    /// the `R x k` strided entries `a[q * rs + i * cs]` of one allocation, `b` to `k` rows of 32
    /// values, and `c` to `R` rows of `cols` values at stride `ldc` (`(R - 1) * ldc + cols`
    /// writable entries; nothing past them is touched, nor any pointer formed past them).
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
        if HALF {
            for i in 0..k {
                // SAFETY: `i < k`: row `i` of the panel, `b[i * 32 .. i * 32 + 32]`, and the
                // entries `a[q * rs + i * cs]` (`q < R`) are inside what the caller vouches for.
                unsafe {
                    let b0 = _mm512_loadu_ps(b.add(i * 32));
                    let ai = a.add(i * cs);
                    for (q, c) in c0.iter_mut().enumerate() {
                        *c = _mm512_fmadd_ps(_mm512_set1_ps(*ai.add(q * rs)), b0, *c);
                    }
                }
            }
        } else {
            for i in 0..k {
                // SAFETY: as in the half-width loop above (both halves of panel row `i`).
                unsafe {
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
            // SAFETY: row `q < R` of the output starts `q * ldc` entries into it, inside `c`'s
            // `(R - 1) * ldc + cols` entries; the masked load and store touch only its first
            // `min(cols, 16)` entries (lanes off in `m0` are neither read nor written).
            let p = unsafe { c.add(q * ldc) };
            let mut v0 = c0[q];
            if acc {
                // SAFETY: as for the store below.
                v0 = _mm512_add_ps(v0, unsafe { _mm512_maskz_loadu_ps(m0, p) });
            }
            // SAFETY: the lanes on in `m0`, `p[..min(cols, 16)]`, lie in row `q` (see above).
            unsafe { _mm512_mask_storeu_ps(p, m0, v0) };
            if !HALF {
                // Only here, where `cols > 16`, is the second half's pointer formed: for a
                // narrower panel `p + 16` may lie past the end of `c`, and `ptr::add` past the
                // end of an allocation is undefined behaviour even if nothing is read there.
                // SAFETY: `16 < cols`, so `p + 16` lies inside row `q`; the lanes on in `m1`,
                // `p[16..cols]`, are the rest of the row.
                unsafe {
                    let p1 = p.add(16);
                    let mut v1 = c1[q];
                    if acc {
                        v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, p1));
                    }
                    _mm512_mask_storeu_ps(p1, m1, v1);
                }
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

// The tests, in a file of their own beside this one (the path is spelt out so that the bench and
// the Miri harness, which compile this file by its path, find them too).
#[cfg(test)]
#[path = "gemm_tests.rs"]
mod tests;
