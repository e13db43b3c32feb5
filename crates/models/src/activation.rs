//! Faster tanh for training on the flex backend.
//!
//! Burn 0.22's flex backend evaluates `tanh` one element at a time with the C library's `tanhf`,
//! on one core below 256K elements, and autodiff's backward recomputes it and then runs four more
//! passes (`y * y`, negate, `+ 1`, `* grad`). On the reference MLP (19 -> 256 -> 256, batch 256)
//! that activation costs more than the matrix products. Three replacements, each a drop-in for
//! `x.tanh()` on any device:
//!
//! * [`fused_tanh`]: one custom autodiff operation: the forward keeps `y = tanh(x)` for the
//!   backward, which is one pass `g * (1 - y * y)`; both split over the rayon pool from 256K
//!   values on (smaller passes are cheaper than a hand-over to another thread). The values are
//!   those of Burn's tanh bit for bit (the same `f32::tanh`, the same rounding in the backward).
//! * [`fast_tanh`]: the same operation with a branch-free rational approximation of tanh
//!   ([`tanh_approx`], within 3e-7 of the exact value) that the compiler vectorises (AVX2 + FMA
//!   chosen at run time where the CPU has them).
//! * [`sigmoid_tanh`]: `2 sigmoid(2x) - 1` in Burn's own operations (no custom code).
//!
//! The custom operations run only on flex, plain or under autodiff without gradient
//! checkpointing; on any other device or dtype they fall back to `x.tanh()`.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

/// Elements per rayon task in the pointwise kernels.
const CHUNK: usize = 64 * 1024;

/// Elements below which a pointwise kernel runs on the calling thread alone: a pass over 256K
/// values takes about as long as handing half of it to another thread and waiting for it (the
/// issue-11 note has the measurements; flex's own pointwise kernels split at the same size).
const PARALLEL_ELEMENTS: usize = 256 * 1024;

/// Whether a pointwise pass over `len` values is split over the rayon pool.
fn split(len: usize) -> bool {
    len >= PARALLEL_ELEMENTS && rayon::current_num_threads() > 1
}

/// Clamp beyond which the rational approximation is exactly ±1 to f32 precision.
const TANH_CLAMP: f32 = 7.905_311;

/// tanh(x) as a rational function: x p(x^2) / q(x^2), degree 13 over degree 6, on x clamped to
/// ±7.9 (where tanh is 1 to f32 precision). Branch-free, so loops over slices vectorise. Within
/// 3e-7 of the exact value everywhere (a test checks it on a dense grid).
#[inline(always)]
pub fn tanh_approx(x: f32) -> f32 {
    let x = x.clamp(-TANH_CLAMP, TANH_CLAMP);
    let x2 = x * x;
    let mut p = -2.760_768_5e-16f32;
    p = p.mul_add(x2, 2.000_188e-13);
    p = p.mul_add(x2, -8.604_672e-11);
    p = p.mul_add(x2, 5.122_297e-8);
    p = p.mul_add(x2, 1.485_722_4e-5);
    p = p.mul_add(x2, 6.372_619e-4);
    p = p.mul_add(x2, 4.893_524_6e-3);
    let mut q = 1.198_258_4e-6f32;
    q = q.mul_add(x2, 1.185_347_1e-4);
    q = q.mul_add(x2, 2.268_434_6e-3);
    q = q.mul_add(x2, 4.893_525e-3);
    x * p / q
}

/// The logistic sigmoid through [`tanh_approx`]: `0.5 + 0.5 tanh(x / 2)` (within 2e-7).
#[inline(always)]
pub fn sigmoid_approx(x: f32) -> f32 {
    0.5f32.mul_add(tanh_approx(0.5 * x), 0.5)
}

/// Runs `body` compiled for AVX2 + FMA where the CPU has them (chosen at run time), for FMA alone
/// where it has only that, else for the baseline target. `body` must be `#[inline(always)]` for
/// the target features to reach it. The features change speed, never a value: Rust contracts no
/// `a * b + c` into a fused operation by itself, and [`f32::mul_add`] is fused on every target.
#[inline(always)]
pub(crate) fn with_simd<R>(body: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn avx2<R>(body: impl FnOnce() -> R) -> R {
            body()
        }
        #[target_feature(enable = "fma")]
        fn fma<R>(body: impl FnOnce() -> R) -> R {
            body()
        }
        if std::arch::is_x86_feature_detected!("fma") {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has the features the function is compiled for (checked above).
                return unsafe { avx2(body) };
            }
            // SAFETY: the CPU has FMA, the one feature the function is compiled for.
            return unsafe { fma(body) };
        }
    }
    body()
}

/// Which tanh a fused operation evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TanhKind {
    /// `f32::tanh`, as flex's own tanh.
    Exact,
    /// [`tanh_approx`].
    Approx,
}

#[inline(always)]
fn tanh_slice_exact(x: &[f32], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = x.tanh();
    }
}

#[inline(always)]
fn tanh_slice_approx(x: &[f32], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = tanh_approx(x);
    }
}

/// `out = g * (1 - y * y)`, rounded as Burn's backward rounds it.
#[inline(always)]
fn tanh_grad_slice(y: &[f32], g: &[f32], out: &mut [f32]) {
    for ((o, &y), &g) in out.iter_mut().zip(y).zip(g) {
        *o = g * (1.0 - y * y);
    }
}

/// Applies `f(input chunk, output chunk)` over the slice, in parallel for large slices.
fn par_zip(x: &[f32], out: &mut [f32], f: impl Fn(&[f32], &mut [f32]) + Sync) {
    if !split(x.len()) {
        f(x, out);
    } else {
        out.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(o, x)| f(x, o));
    }
}

/// A flex tensor's f32 values in row-major order (copied only if it is a strided view).
pub(crate) fn flex_values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().expect("contiguous f32").to_vec()),
    }
}

/// A contiguous flex f32 tensor of `shape` holding `values`.
pub(crate) fn flex_from(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

fn tanh_forward(x: &FlexTensor, kind: TanhKind) -> FlexTensor {
    let shape = x.layout().shape().to_vec();
    let xs = flex_values(x);
    let mut y = vec![0.0f32; xs.len()];
    match kind {
        TanhKind::Exact => par_zip(&xs, &mut y, tanh_slice_exact),
        TanhKind::Approx => par_zip(&xs, &mut y, |x, y| with_simd(|| tanh_slice_approx(x, y))),
    }
    flex_from(y, shape)
}

fn tanh_backward(y: &FlexTensor, grad: &FlexTensor) -> FlexTensor {
    let shape = y.layout().shape().to_vec();
    let ys = flex_values(y);
    let gs = flex_values(grad);
    let mut out = vec![0.0f32; ys.len()];
    if !split(ys.len()) {
        with_simd(|| tanh_grad_slice(&ys, &gs, &mut out));
    } else {
        out.par_chunks_mut(CHUNK)
            .zip(ys.par_chunks(CHUNK).zip(gs.par_chunks(CHUNK)))
            .for_each(|(o, (y, g))| with_simd(|| tanh_grad_slice(y, g, o)));
    }
    flex_from(out, shape)
}

/// The backward of the fused tanh; its state is the forward's output.
#[derive(Debug)]
struct TanhBackward;

impl Backward<Flex, 1> for TanhBackward {
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Ops { parents, node, state } = ops;
        unary::<Flex, _>(parents, node, grads, |grad| tanh_backward(&state, &grad));
    }
}

fn fused<const D: usize>(x: Tensor<D>, kind: TanhKind) -> Tensor<D> {
    if x.dtype() != DType::F32 {
        return x.tanh();
    }
    if let Ok(p) = x.clone().try_into_primitive::<Flex>() {
        return Tensor::from_primitive::<Flex>(tanh_forward(&p, kind));
    }
    let Ok(ad) = x.clone().try_into_primitive::<Autodiff<Flex, NoCheckpointing>>() else {
        return x.tanh();
    };
    drop(x);
    let (input, guard) = ad.into_parts();
    let y = tanh_forward(&input, kind);
    drop(input);
    let out = match TanhBackward.prepare::<NoCheckpointing>([guard]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(y.clone(), y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Tensor::from_primitive::<Autodiff<Flex, NoCheckpointing>>(out)
}

/// `tanh(x)` with Burn's values bit for bit, as one fused forward and one fused backward pass,
/// both split over the rayon pool above 256K values (see the module notes).
pub fn fused_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(x, TanhKind::Exact)
}

/// `tanh(x)` by [`tanh_approx`] (within 3e-7 of Burn's), fused and vectorised, forward and
/// backward split over the rayon pool above 256K values (see the module notes).
pub fn fast_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(x, TanhKind::Approx)
}

/// `tanh(x)` as `2 sigmoid(2x) - 1` in Burn's operations.
pub fn sigmoid_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    burn::tensor::activation::sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}
