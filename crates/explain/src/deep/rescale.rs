//! DeepLIFT's rescale rule: the multipliers of one unit against a block of background rows, and
//! their application to the stacked backward buffers.

use crate::model::{Activation, RESCALE_EPS};
use crate::simd;

/// `R (.) M[:, S]` in place, for every output's row block of the stacked buffer.
pub(super) fn apply_multipliers(act: Activation, mult: &[f64], support: &[usize], n: usize, buf: &mut [f64]) {
    if act != Activation::Identity {
        scale_blocks(mult, support, n, buf);
    }
}

simd::multiversion! {
    fn scale_blocks(mult: &[f64], support: &[usize], n: usize, buf: &mut [f64]) {
        let rows = buf.len() / support.len().max(1);
        for (k, &u) in support.iter().enumerate() {
            let m = &mult[u * n..(u + 1) * n];
            for blk in buf[k * rows..(k + 1) * rows].chunks_exact_mut(n) {
                blk.iter_mut().zip(m).for_each(|(v, m)| *v *= m);
            }
        }
    }
}

simd::multiversion! {
    /// `(ax - ab) / (zx - zb)` elementwise, the division by Newton steps (a tenth of the whole
    /// run was vector division). Where `zx - zb` is zero or tiny the result is meaningless and
    /// [`rescale_column`] replaces it.
    fn quotients(ax: f64, zx: f64, zb: &[f64], ab: &[f64], out: &mut [f64]) {
        for ((m, &z), &a) in out.iter_mut().zip(zb).zip(ab) {
            let d = zx - z;
            *m = (ax - a) * simd::recip(d.abs().max(f64::MIN_POSITIVE)).copysign(d);
        }
    }
}

/// Rescale multipliers of one unit against a block of background rows.
pub(super) fn rescale_column(act: Activation, zx: f64, ax: f64, zb: &[f64], ab: &[f64], out: &mut [f64]) {
    if act == Activation::Identity {
        out.fill(1.0);
        return;
    }
    quotients(ax, zx, zb, ab, out);
    // Rare near-equal pre-activations: the quotient lost its digits (or is 0/0); use f' there.
    for ((m, &z), &a) in out.iter_mut().zip(zb).zip(ab) {
        if (zx - z).abs() <= RESCALE_EPS {
            *m = act.rescale(zx, z, ax, a);
        }
    }
}
