//! The batch of a fused layer split over threads (contiguous ranges of rows, each running the
//! whole sequence), and its buffers copied between batch-major and time-major order.

use crate::kernels::gemm;
use crate::kernels::pool::scratch;

/// Contiguous batch ranges `(first, rows)` of the recurrence, one per rayon thread (at least
/// [`gemm::MR`] rows each): the batch rows never interact, so each range runs the whole sequence
/// on its own thread. Every row's arithmetic is the same whatever the split.
pub(super) fn chunks(nb: usize) -> Vec<(usize, usize)> {
    let threads = rayon::current_num_threads().max(1);
    let per = nb.div_ceil(threads).div_ceil(gemm::MR).max(1) * gemm::MR;
    (0..nb).step_by(per).map(|b0| (b0, per.min(nb - b0))).collect()
}

/// Splits a time-major `[steps, nb, w]` buffer into, per chunk, its rows at every step.
pub(super) fn split<'a>(buf: &'a mut [f32], nb: usize, w: usize, chunks: &[(usize, usize)]) -> Vec<Vec<&'a mut [f32]>> {
    let mut out: Vec<Vec<&mut [f32]>> = chunks.iter().map(|_| Vec::new()).collect();
    for step in buf.chunks_mut(nb * w) {
        let mut rest = step;
        for (part, &(_, rows)) in out.iter_mut().zip(chunks) {
            let (head, tail) = rest.split_at_mut(rows * w);
            part.push(head);
            rest = tail;
        }
    }
    out
}

/// Runs `job` on every chunk, in parallel when there are several.
pub(super) fn each_chunk<T: Send>(parts: Vec<T>, job: impl Fn(T) + Sync + Send) {
    use rayon::prelude::*;
    if parts.len() > 1 { parts.into_par_iter().for_each(job) } else { parts.into_iter().for_each(job) }
}

/// `[B, T, F]` to `[T, B, F]`.
pub(super) fn batch_to_time_major(v: &[f32], nb: usize, nt: usize, f: usize) -> Vec<f32> {
    let mut out = scratch(nb * nt * f);
    for b in 0..nb {
        for t in 0..nt {
            out[(t * nb + b) * f..(t * nb + b + 1) * f].copy_from_slice(&v[(b * nt + t) * f..(b * nt + t + 1) * f]);
        }
    }
    out
}

/// `[T, B, F]` to `[B, T, F]`.
pub(super) fn time_to_batch_major(v: &[f32], nt: usize, nb: usize, f: usize) -> Vec<f32> {
    let mut out = scratch(v.len());
    for t in 0..nt {
        for b in 0..nb {
            out[(b * nt + t) * f..(b * nt + t + 1) * f].copy_from_slice(&v[(t * nb + b) * f..(t * nb + b + 1) * f]);
        }
    }
    out
}

/// Copies the time-major hidden states `hiddens` (`[T + 1][B][H]`, step 0 the initial state) into
/// the first `B T H` values of `out`, batch-major (`[B][T][H]`, steps 1..=T).
pub(super) fn batch_major(hiddens: &[f32], nb: usize, nt: usize, nh: usize, out: &mut [f32]) {
    let bh = nb * nh;
    for b in 0..nb {
        for t in 0..nt {
            let o = (b * nt + t) * nh;
            out[o..o + nh].copy_from_slice(&hiddens[(t + 1) * bh + b * nh..(t + 1) * bh + (b + 1) * nh]);
        }
    }
}
