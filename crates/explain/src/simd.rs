//! Vectorisable activation functions and their runtime dispatch.
//!
//! `f64::tanh` calls libm one value at a time (tens of nanoseconds); KernelSHAP evaluates the model
//! on tens of millions of synthetic rows, so the activations would cost more than the matrix
//! products. These kernels use only correctly rounded operations (`+ - * /`, `mul_add`, bit
//! manipulation), so the compiler may vectorise them and every instruction set gives bit-identical
//! results: `mul_add` is one FMA instruction where the CPU has FMA and libm's exact `fma`
//! elsewhere. The scalar [`tanh`] and the slice kernels therefore agree exactly.

use crate::model::Activation;

const LOG2E: f64 = std::f64::consts::LOG2_E;
// ln 2 split in a high part exact in few bits and a low part (Cody-Waite), so that `x - k ln 2` is
// computed without cancellation error.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
// Adding 1.5 * 2^52 rounds to the nearest integer and leaves it in the low mantissa bits.
const SHIFTER: f64 = 6_755_399_441_055_744.0;

/// `exp(x)` for finite `x`, clamped to the normal range; relative error about 1e-16.
#[inline(always)]
pub(crate) fn exp(x: f64) -> f64 {
    let x = x.clamp(-708.0, 709.0);
    let t = x.mul_add(LOG2E, SHIFTER);
    let k = t - SHIFTER;
    let r = (-k).mul_add(LN2_LO, (-k).mul_add(LN2_HI, x));
    // Taylor series to r^13: |r| <= ln2/2 makes the truncation error below 2e-17.
    let mut p: f64 = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p.mul_add(r, c);
    }
    // 2^k built from the integer k left in t's low bits.
    let ki = t.to_bits().wrapping_sub(SHIFTER.to_bits());
    p * f64::from_bits(ki.wrapping_add(1023) << 52)
}

/// `1 / a` for positive `a` with `a` and `1 / a` normal, without a division: vector division was
/// the slowest instruction of these kernels and bounded the whole KernelSHAP run (and DeepSHAP's
/// multipliers). A bit-trick first guess (relative error below 0.13) and five Newton steps
/// `y (2 - a y)` reach full precision.
#[inline(always)]
pub(crate) fn recip(a: f64) -> f64 {
    let mut y = f64::from_bits(0x7FDE_6238_2000_0000u64.wrapping_sub(a.to_bits()));
    for _ in 0..5 {
        y *= (-a).mul_add(y, 2.0);
    }
    y
}

/// `tanh(x)`, absolute error about 2e-16 (it is computed as `1 - 2 / (exp(2|x|) + 1)`); NaN for
/// NaN.
#[inline(always)]
pub(crate) fn tanh(x: f64) -> f64 {
    // tanh(20) is 1 to the last bit; the clamp keeps exp(2|x|) + 1 in recip's range. Not
    // `min(20.0)`, which takes 20 for NaN (and so gave +-1): a NaN fails the comparison and
    // passes through `exp` and `recip` as NaN.
    let a = x.abs();
    let e = exp(2.0 * if a > 20.0 { 20.0 } else { a });
    (-2.0f64).mul_add(recip(e + 1.0), 1.0).copysign(x)
}

/// The logistic function `1 / (1 + exp(-x))`; NaN for NaN (`clamp` keeps a NaN).
#[inline(always)]
pub(crate) fn sigmoid(x: f64) -> f64 {
    // Beyond +-700 the result is 1 or below 1e-304; the clamp keeps 1 / a normal.
    recip(1.0 + exp(-x.clamp(-700.0, 700.0)))
}

const LN2_HI_F32: f32 = 0.693_359_4;
const LN2_LO_F32: f32 = -2.121_944_4e-4;
const SHIFTER_F32: f32 = 12_582_912.0; // 1.5 * 2^23

/// `exp(x)` in `f32`, clamped to the normal range; relative error about 2e-7.
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let t = x.mul_add(std::f32::consts::LOG2_E, SHIFTER_F32);
    let k = t - SHIFTER_F32;
    let r = (-k).mul_add(LN2_LO_F32, (-k).mul_add(LN2_HI_F32, x));
    // Taylor series to r^6: truncation about 1e-7 for |r| <= ln2/2, one or two ulp.
    let mut p: f32 = 1.0 / 720.0;
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p.mul_add(r, c);
    }
    let ki = t.to_bits().wrapping_sub(SHIFTER_F32.to_bits());
    p * f32::from_bits(ki.wrapping_add(127) << 23)
}

/// `f32` [`recip`]: three Newton steps reach full `f32` precision.
#[inline(always)]
fn recip_f32(a: f32) -> f32 {
    let mut y = f32::from_bits(0x7EF3_11C3u32.wrapping_sub(a.to_bits()));
    for _ in 0..3 {
        y *= (-a).mul_add(y, 2.0);
    }
    y
}

/// `tanh(x)` in `f32` (absolute error about 2e-7); NaN for NaN (see [`tanh`]).
#[inline(always)]
pub(crate) fn tanh_f32(x: f32) -> f32 {
    let a = x.abs();
    let e = exp_f32(2.0 * if a > 10.0 { 10.0 } else { a });
    (-2.0f32).mul_add(recip_f32(e + 1.0), 1.0).copysign(x)
}

/// `max(x, 0)`, NaN for NaN (`f64::max` alone takes 0 for NaN). Every other input gives the
/// bits `x.max(0.0)` gives.
#[inline(always)]
pub(crate) fn relu(x: f64) -> f64 {
    if x.is_nan() { x } else { x.max(0.0) }
}

/// `f32` [`relu`].
#[inline(always)]
fn relu_f32(x: f32) -> f32 {
    if x.is_nan() { x } else { x.max(0.0) }
}

#[inline(always)]
fn apply_body_f32(act: Activation, xs: &mut [f32]) {
    match act {
        Activation::Identity => {}
        Activation::Relu => xs.iter_mut().for_each(|x| *x = relu_f32(*x)),
        Activation::Tanh => xs.iter_mut().for_each(|x| *x = tanh_f32(*x)),
        Activation::Sigmoid => xs.iter_mut().for_each(|x| *x = recip_f32(1.0 + exp_f32(-x.clamp(-80.0, 80.0)))),
    }
}

#[inline(always)]
fn apply_body(act: Activation, xs: &mut [f64]) {
    match act {
        Activation::Identity => {}
        Activation::Relu => xs.iter_mut().for_each(|x| *x = relu(*x)),
        Activation::Tanh => xs.iter_mut().for_each(|x| *x = tanh(*x)),
        Activation::Sigmoid => xs.iter_mut().for_each(|x| *x = sigmoid(*x)),
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Level {
    Generic,
    #[cfg(target_arch = "x86_64")]
    V3,
    #[cfg(target_arch = "x86_64")]
    V4,
}

pub(crate) fn level() -> Level {
    static LEVEL: std::sync::OnceLock<Level> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
                return Level::V4;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Level::V3;
            }
        }
        Level::Generic
    })
}

/// Defines `fn name(args)` whose body is compiled three times (AVX-512, AVX2, baseline) and
/// picked at run time. Only for IEEE-exact elementwise work (no reassociation, no fused
/// multiply-add), so every version gives the same bits.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])* $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512dq")]
            fn v4($($arg: $ty),*) {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn v3($($arg: $ty),*) {
                body($($arg),*)
            }
            match $crate::simd::level() {
                $crate::simd::Level::Generic => body($($arg),*),
                // SAFETY: `level()` returns V4 only after detecting AVX-512F and AVX-512DQ.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Level::V4 => unsafe { v4($($arg),*) },
                // SAFETY: `level()` returns V3 only after detecting AVX2 and FMA.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Level::V3 => unsafe { v3($($arg),*) },
            }
        }
    };
}
pub(crate) use multiversion;

multiversion! {
    /// Applies `act` to every element of `xs`, with the widest vector instructions the CPU has.
    pub(crate) fn apply_in_place(act: Activation, xs: &mut [f64]) {
        apply_body(act, xs)
    }
}
multiversion! {
    /// [`apply_in_place`] for `f32` activations.
    pub(crate) fn apply_in_place_f32(act: Activation, xs: &mut [f32]) {
        apply_body_f32(act, xs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_tanh_match_libm() {
        let mut worst_exp = 0.0f64;
        let mut worst_tanh = 0.0f64;
        for i in -40_000..=40_000 {
            let x = f64::from(i) * 1e-3 * 1.7;
            let e = exp(x);
            worst_exp = worst_exp.max(((e - x.exp()) / x.exp()).abs());
            worst_tanh = worst_tanh.max((tanh(x) - x.tanh()).abs());
        }
        assert!(worst_exp < 4e-16, "exp relative error {worst_exp}");
        assert!(worst_tanh < 4e-16, "tanh absolute error {worst_tanh}");
        assert!(tanh(0.0).abs() <= f64::EPSILON);
        assert_eq!(tanh(1e3), 1.0);
        assert_eq!(tanh(-1e3), -1.0);
        assert!(sigmoid(-1e4) >= 0.0 && sigmoid(-1e4) < 1e-300);
        let mut worst_sig = 0.0f64;
        for i in -10_000..=10_000 {
            let x = f64::from(i) * 1e-3 * 3.0;
            worst_sig = worst_sig.max((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs());
        }
        assert!(worst_sig < 4e-16, "sigmoid absolute error {worst_sig}");
        for a in [1e-300, 1e-7, 0.3, 1.0, 1.5, 2.0, 3.7, 1e3, 1e10, 1e300] {
            assert!((recip(a) * a - 1.0).abs() < 3e-16, "recip({a})");
        }
        for a in [1.0f32, 1.5, 2.0, 3.7, 1e3, 1e10, 1e30] {
            assert!((recip_f32(a) * a - 1.0).abs() < 3e-7, "recip_f32({a})");
        }
        assert!((sigmoid(1e4) - 1.0).abs() <= f64::EPSILON);
    }

    #[test]
    fn f32_kernels_are_accurate() {
        for i in -20_000..=20_000 {
            let x = i as f32 * 1e-3 * 4.3;
            let want = f64::from(x).tanh();
            assert!((f64::from(tanh_f32(x)) - want).abs() < 4e-7, "tanh at {x}");
            let e = f64::from(x).exp();
            assert!(((f64::from(exp_f32(x)) - e) / e).abs() < 4e-7, "exp at {x}");
        }
        let mut v = vec![-100.0f32, -1.0, 0.0, 1.0, 100.0];
        apply_in_place_f32(Activation::Sigmoid, &mut v);
        assert!(v[0] >= 0.0 && v[0] < 1e-30, "{v:?}");
        assert!((v[2] - 0.5).abs() <= f32::EPSILON && (v[4] - 1.0).abs() <= f32::EPSILON, "{v:?}");
    }

    /// A NaN entering an activation leaves it as NaN, in every kernel (scalar, slice, f64 and
    /// f32): an activation that turned it into +-1 (tanh) or 0 (ReLU) would hide a broken input
    /// or model behind plausible numbers.
    #[test]
    fn nan_propagates_through_every_activation() {
        let acts = [Activation::Identity, Activation::Relu, Activation::Tanh, Activation::Sigmoid];
        for nan in [f64::NAN, -f64::NAN] {
            assert!(tanh(nan).is_nan() && sigmoid(nan).is_nan() && relu(nan).is_nan());
            assert!(tanh_f32(nan as f32).is_nan() && relu_f32(nan as f32).is_nan());
            for act in acts {
                assert!(act.apply(nan).is_nan(), "{act:?}.apply(NaN)");
                // Long enough for the vector loops, the NaN in the vector part and in the tail.
                let mut v: Vec<f64> = (0..37).map(|i| f64::from(i) * 0.1 - 1.0).collect();
                v[5] = nan;
                v[36] = nan;
                apply_in_place(act, &mut v);
                assert!(v[5].is_nan() && v[36].is_nan(), "{act:?} on f64 slices: {v:?}");
                assert!(v.iter().enumerate().all(|(i, x)| x.is_nan() == (i == 5 || i == 36)), "{act:?}: {v:?}");
                let mut v: Vec<f32> = (0..37).map(|i| i as f32 * 0.1 - 1.0).collect();
                v[5] = nan as f32;
                v[36] = nan as f32;
                apply_in_place_f32(act, &mut v);
                assert!(v[5].is_nan() && v[36].is_nan(), "{act:?} on f32 slices: {v:?}");
                assert!(v.iter().enumerate().all(|(i, x)| x.is_nan() == (i == 5 || i == 36)), "{act:?}: {v:?}");
            }
        }
        // Infinities still saturate.
        assert_eq!((tanh(f64::INFINITY), tanh(f64::NEG_INFINITY)), (1.0, -1.0));
        assert_eq!((relu(f64::INFINITY), relu(f64::NEG_INFINITY)), (f64::INFINITY, 0.0));
    }

    #[test]
    fn slice_kernels_equal_scalar() {
        let xs: Vec<f64> = (0..1000).map(|i| (f64::from(i) - 500.0) * 0.031).collect();
        for act in [Activation::Tanh, Activation::Sigmoid, Activation::Relu, Activation::Identity] {
            let mut v = xs.clone();
            apply_in_place(act, &mut v);
            for (a, &x) in v.iter().zip(&xs) {
                assert_eq!(a.to_bits(), act.apply(x).to_bits(), "{act:?} at {x}");
            }
        }
    }
}
