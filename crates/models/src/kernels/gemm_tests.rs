//! The kernel against a naive product and a fused multiply-add reference, on every panel width
//! and both kernels (`crates/models/miri` runs these under Miri).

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
    let shapes =
        [(1, 1, 1), (3, 5, 7), (9, 17, 33), (64, 40, 100), (13, 3, 70), (10, 600, 40), (300, 530, 70), (400, 70, 90)];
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
#[cfg_attr(miri, ignore = "hours under Miri; the exactly sized outputs test covers every path")]
fn products_match_a_naive_loop() {
    check(Kernel::best());
    check(Kernel::Portable);
}

/// The AVX-512 kernel's arithmetic, one output at a time: over each `KC`-deep block of the
/// inner dimension a sum from zero by fused multiply-adds in the order `i = 0, 1, ..`, then
/// stored (the first block, not accumulating) or added to the output.
fn fma_reference(a: &[f32], m: usize, k: usize, b: &[f32], n: usize, c: &mut [f32], accumulate: bool) {
    for r in 0..m {
        for j in 0..n {
            for k0 in (0..k).step_by(KC) {
                let s = (k0..k.min(k0 + KC)).fold(0.0f32, |s, i| a[r * k + i].mul_add(b[i * n + j], s));
                let o = &mut c[r * n + j];
                *o = if accumulate || k0 > 0 { *o + s } else { s };
            }
        }
    }
}

/// Values with long mantissas, so that a product rounded apart from its sum shows.
fn values(n: usize, salt: u32) -> Vec<f32> {
    (0..n as u32)
        .map(|i| {
            let h = (i ^ salt).wrapping_mul(0x9e37_79b9).rotate_left(13).wrapping_mul(0x85eb_ca6b);
            (h >> 8) as f32 / (1u32 << 23) as f32 - 1.0
        })
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every panel width from 1 to 33 columns (one full panel and one of one column), every row
/// count of a kernel call and one more, one and several `KC` blocks, with the output exactly
/// the product's size: no slack after it, so a write (or, under Miri, a pointer formed) past
/// its end is caught by Miri, a sanitizer or valgrind (`crates/models/miri` runs these tests
/// under Miri, the AVX-512 kernel included). Both kernels must give the fused reference's bits.
#[test]
fn every_panel_width_fits_an_exactly_sized_output_and_rounds_as_the_reference() {
    // Under Miri (minutes per thousand products) one depth and the row counts of one and of
    // two kernel calls.
    let ks: &[usize] = if cfg!(miri) { &[3] } else { &[1, 3, 70, KC + 45] };
    let rows: Vec<usize> = if cfg!(miri) { vec![1, MR + 1] } else { (1..=MR + 1).collect() };
    for kernel in [Kernel::best(), Kernel::Portable] {
        for &k in ks {
            for &m in &rows {
                for n in 1..=NR + 1 {
                    let (a, b) = (values(m * k, 1), values(k * n, 2));
                    let packed = Packed::new(View::rows(&b, k, n));
                    for accumulate in [false, true] {
                        let mut want = values(m * n, 3);
                        fma_reference(&a, m, k, &b, n, &mut want, accumulate);
                        for rhs in [Rhs::Packed(&packed), Rhs::View(View::rows(&b, k, n))] {
                            // Exactly `m n` entries, in an allocation of its own.
                            let mut got = values(m * n, 3).into_boxed_slice();
                            gemm(kernel, View::rows(&a, m, k), rhs, &mut got, accumulate, false);
                            assert!(
                                bits(&got) == bits(&want),
                                "{kernel:?} {m}x{k}x{n} accumulate {accumulate}: not the fused reference's bits"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// The portable kernel gives the AVX-512 kernel's bits, block by block as `gemm` calls them
/// (and both the fused reference's). Where the CPU has no AVX-512 only the portable kernel is
/// compared with the reference, and the test says so.
#[test]
fn the_portable_kernel_matches_the_avx512_one() {
    let (m, k, n) = if cfg!(miri) { (9, 5, 37) } else { (37, 300, 75) };
    let (a, b) = (values(m * k, 4), values(k * n, 5));
    let packed = Packed::new(View::rows(&b, k, n));
    let run = |avx: bool, acc: bool| {
        let mut got = values(m * n, 6);
        for p in 0..n.div_ceil(NR) {
            let cols = NR.min(n - p * NR);
            let panel = &packed.data[p * k * NR..(p + 1) * k * NR];
            for r0 in (0..m).step_by(MR) {
                let r = MR.min(m - r0);
                let out = &mut got[r0 * n + p * NR..];
                with_simd(|| micro(avx, r, View::rows(&a, m, k), r0, 0, k, panel, out, n, cols, acc));
            }
        }
        got
    };
    for acc in [false, true] {
        let portable = run(false, acc);
        // One block of depth `k` (`micro` is called here with the whole inner dimension).
        let mut want = values(m * n, 6);
        for r in 0..m {
            for j in 0..n {
                let s = (0..k).fold(0.0f32, |s, i| a[r * k + i].mul_add(b[i * n + j], s));
                want[r * n + j] = if acc { want[r * n + j] + s } else { s };
            }
        }
        assert!(bits(&portable) == bits(&want), "portable kernel, acc {acc}: not the fused reference's bits");
        if avx512_present() {
            assert!(bits(&run(true, acc)) == bits(&portable), "acc {acc}: the kernels' bits differ");
        }
    }
    if !avx512_present() {
        eprintln!(
            "the_portable_kernel_matches_the_avx512_one: SKIPPED the AVX-512 kernel (this CPU has no \
             AVX-512F); the portable kernel was compared with the fused reference only"
        );
    }
}
