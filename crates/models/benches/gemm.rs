//! Throughput of the crate's dense kernel (`kernels/gemm.rs`) on the products of a 2 x 200 LSTM
//! step at batch 64, sequence 40 (`cargo bench -p causarm-models --bench gemm`): the per-step
//! products against the packed recurrent weight, then the whole-sequence ones (projections and
//! weight gradients, operands read transposed where the layers read them so), each in GFLOP/s of
//! on-CPU time of this thread (the machine may be shared), best of five batches. Each row runs on
//! [`Kernel::best`] (AVX-512 where the CPU has it) and on the portable kernel, which rounds alike.
//!
//! The kernel is crate-private; this bench compiles its source (and that of the buffer pool and of
//! the SIMD dispatch it uses) into itself, so it times the very code the models run.

#[path = "../src/activation.rs"]
#[allow(dead_code)]
mod activation;

// At the crate root, as `gemm`'s `super::pool` needs.
#[path = "../src/kernels/gemm.rs"]
#[allow(dead_code)]
mod gemm;
#[path = "../src/kernels/pool.rs"]
#[allow(dead_code)]
mod pool;

use gemm::{Kernel, Packed, Rhs, View, gemm};

/// On-CPU seconds of this thread so far (0 where `/proc` does not say).
fn cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap_or_default();
    s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0) * 1e-9
}

/// Prints the best time per call of `f` over five batches of `reps` calls, after a warm-up.
fn time(name: &str, (m, k, n): (usize, usize, usize), reps: usize, f: &mut dyn FnMut()) {
    f();
    let mut s = f64::INFINITY;
    for _ in 0..5 {
        let t = cpu();
        for _ in 0..reps {
            f();
        }
        s = s.min((cpu() - t) / reps as f64);
    }
    println!("{name:<48} {m} x {k} x {n}: {:.3} ms, {:.1} GFLOP/s", s * 1e3, 2.0 * (m * k * n) as f64 / s / 1e9);
}

fn view(x: &[f32], r: usize, c: usize, transposed: bool) -> View<'_> {
    if transposed { View::transposed(x, r, c) } else { View::rows(x, r, c) }
}

fn main() {
    let data = |n: usize| (0..n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect::<Vec<f32>>();
    let (a, b) = (data(2560 * 800), data(2560 * 800));
    let w = Packed::new(View::rows(&b[..200 * 800], 200, 800));
    let wb = Packed::new(View::rows(&b[..800 * 200], 800, 200));
    let w2 = Packed::new(View::rows(&b[..200 * 256], 200, 256));
    let mut c = vec![0.0f32; 2560 * 800];
    let mut kernels = vec![Kernel::best()];
    if Kernel::best() != Kernel::Portable {
        kernels.push(Kernel::Portable);
    } else {
        println!("(this CPU has no AVX-512F: the portable kernel only)");
    }
    for kernel in kernels {
        let name = |what: &str| format!("{kernel:?}: {what}");
        time(&name("per step fwd (packed, 32 rows)"), (32, 200, 800), 200, &mut || {
            gemm(kernel, View::rows(&a, 32, 200), Rhs::Packed(&w), &mut c, true, false)
        });
        time(&name("per step fwd (packed, 64 rows)"), (64, 200, 800), 200, &mut || {
            gemm(kernel, View::rows(&a, 64, 200), Rhs::Packed(&w), &mut c, true, false)
        });
        time(&name("per step fwd (packed, 32 rows, n 256)"), (32, 200, 256), 500, &mut || {
            gemm(kernel, View::rows(&a, 32, 200), Rhs::Packed(&w2), &mut c, true, false)
        });
        time(&name("per step bwd (packed, 32 rows)"), (32, 800, 200), 200, &mut || {
            gemm(kernel, View::rows(&a, 32, 800), Rhs::Packed(&wb), &mut c, false, false)
        });
        // The whole-sequence products: name, m, k, n, and whether the left / right operand is read
        // transposed.
        let products = [
            ("input projection", 2560, 200, 800, false, true),
            ("dW (a^T b)", 200, 2560, 800, true, false),
            ("dW other way (a^T b)", 800, 2560, 200, true, false),
            ("dW_ih layer 0 (a^T b)", 52, 2560, 800, true, false),
            ("dW_ih layer 0 other way", 800, 2560, 52, true, false),
            ("dX", 2560, 800, 200, false, false),
        ];
        for (what, m, k, n, lhs_t, rhs_t) in products {
            time(&name(what), (m, k, n), 10, &mut || {
                gemm(kernel, view(&a, m, k, lhs_t), Rhs::View(view(&b, k, n, rhs_t)), &mut c, false, false)
            });
        }
    }
}
