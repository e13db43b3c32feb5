//! Vectorisable activation functions and their runtime dispatch.
//!
//! `f64::tanh` calls libm one value at a time (tens of nanoseconds); KernelSHAP evaluates the model
//! on tens of millions of synthetic rows, so the activations would cost more than the matrix
//! products. These kernels use only IEEE-exact operations (no fused multiply-add, no libm), so the
//! compiler may vectorise them and every instruction set gives bit-identical results: the scalar
//! [`tanh`] and the slice kernels agree exactly, whichever CPU runs them.

use crate::model::Activation;

const LOG2E: f64 = std::f64::consts::LOG2_E;
// ln 2 split in a high part exact in few bits and a low part (Cody-Waite), so that `x - k ln 2` is
// computed without cancellation error.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
// Adding 1.5 * 2^52 rounds to the nearest integer and leaves it in the low mantissa bits.
const SHIFTER: f64 = 6_755_399_441_055_744.0;

/// `exp(x)` for finite `x`, clamped to the normal range; relative error about 1e-16.
#[inline(always)]
pub(crate) fn exp(x: f64) -> f64 {
    let x = x.clamp(-708.0, 709.0);
    let t = x * LOG2E + SHIFTER;
    let k = t - SHIFTER;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Taylor series to r^13: |r| <= ln2/2 makes the truncation error below 2e-17.
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k built from the integer k left in t's low bits.
    let ki = t.to_bits().wrapping_sub(SHIFTER.to_bits());
    let scale = f64::from_bits(ki.wrapping_add(1023) << 52);
    p * scale
}

/// `tanh(x)`, absolute error about 2e-16 (it is computed as `1 - 2 / (exp(2|x|) + 1)`).
#[inline(always)]
pub(crate) fn tanh(x: f64) -> f64 {
    let e = exp(2.0 * x.abs());
    let t = 1.0 - 2.0 / (e + 1.0);
    t.copysign(x)
}

/// The logistic function `1 / (1 + exp(-x))`.
#[inline(always)]
pub(crate) fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + exp(-x))
}

#[inline(always)]
fn apply_body(act: Activation, xs: &mut [f64]) {
    match act {
        Activation::Identity => {}
        Activation::Relu => xs.iter_mut().for_each(|x| *x = x.max(0.0)),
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
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512dq")
            {
                return Level::V4;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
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
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(tanh(1e3), 1.0);
        assert_eq!(tanh(-1e3), -1.0);
        assert!(sigmoid(-1e4) >= 0.0 && sigmoid(-1e4) < 1e-300);
        assert_eq!(sigmoid(1e4), 1.0);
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
