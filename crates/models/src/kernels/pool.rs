//! Reused f32 buffers for the fused layers.
//!
//! A training step of a 2 x 200 stack allocates some 80 MB of buffers (projections, gate
//! activations, states, gradients) and frees them again; fresh allocations of that size come from
//! the OS each time, and faulting their pages in cost about a sixth of the step. The buffers are
//! kept here instead (a few dozen, bounded in bytes) and handed out again, best fit first.

use std::sync::Mutex;

/// Buffers kept at most.
const KEEP: usize = 48;
/// Bytes kept at most.
const KEEP_BYTES: usize = 512 << 20;

static POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// A buffer of `len` zeros (a kept one if one is large enough).
pub(crate) fn zeroed(len: usize) -> Vec<f32> {
    let mut v = scratch(len);
    v.fill(0.0);
    v
}

/// A buffer of `len` values of no particular value (stale ones from an earlier use), for a
/// caller that writes every entry before it reads any.
pub(crate) fn scratch(len: usize) -> Vec<f32> {
    let found = {
        let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
        let best = pool
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= len)
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i);
        best.map(|i| pool.swap_remove(i))
    };
    match found {
        Some(mut v) => {
            if v.len() >= len {
                v.truncate(len);
            } else {
                v.resize(len, 0.0);
            }
            v
        }
        None => vec![0.0f32; len],
    }
}

/// Gives a buffer back for reuse (dropped if the pool is full).
pub(crate) fn give(v: Vec<f32>) {
    if v.capacity() < 4096 {
        return;
    }
    let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
    let bytes: usize = pool.iter().map(|b| 4 * b.capacity()).sum();
    if pool.len() < KEEP && bytes + 4 * v.capacity() <= KEEP_BYTES {
        pool.push(v);
    }
}
