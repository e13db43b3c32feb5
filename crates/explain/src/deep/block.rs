//! One block of background rows against one row: the rescale multipliers of every layer and
//! `x - b`, then each plan's backward pass down to the inputs as stacked matrix products.

use super::DeepExplainer;
use super::buffers::Scratch;
use super::rescale::{apply_multipliers, rescale_column};
use crate::model::Activation;
use crate::simd;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

impl DeepExplainer<'_> {
    /// Adds the sum over background rows `start..start + n` of `(x - b) * C_b` to `phi`
    /// (`[output][input]`).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn block_phi(
        &self,
        x: &[f64],
        zx: &[Vec<f64>],
        ax: &[Vec<f64>],
        start: usize,
        n: usize,
        s: &mut Scratch,
        phi: &mut [f64],
    ) {
        let layers = self.chain.layers();
        let depth = layers.len();
        let d = self.chain.n_inputs();

        // Multipliers of every layer's units for this block.
        s.mult.resize_with(depth, Vec::new);
        for (l, layer) in layers.iter().enumerate() {
            let w = layer.outputs();
            let m = &mut s.mult[l];
            m.resize(n * w, 0.0);
            let (bz, ba) = (&self.bg_z[l], &self.bg_a[l]);
            for h in 0..w {
                let col = &mut m[h * n..(h + 1) * n];
                rescale_column(
                    layer.activation(),
                    zx[l][h],
                    ax[l][h],
                    &bz.col(h)[start..start + n],
                    &ba.col(h)[start..start + n],
                    col,
                );
            }
        }
        // x - b for the block.
        s.delta.resize(n * d, 0.0);
        for (i, &xi) in x.iter().enumerate() {
            let bcol = &self.bg_x.col(i)[start..start + n];
            for (dst, &b) in s.delta[i * n..(i + 1) * n].iter_mut().zip(bcol) {
                *dst = xi - b;
            }
        }

        s.back.resize_with(self.plans.len(), Vec::new);
        for p in 0..self.plans.len() {
            self.backward(p, n, s, phi);
        }
    }

    /// Adds the block's `sum_b (x - b) * C_b` of `plan`'s outputs to `phi` (`[output][input]`),
    /// from the multipliers and `x - b` in `s`.
    fn backward(&self, p: usize, n: usize, s: &mut Scratch, phi: &mut [f64]) {
        let plan = &self.plans[p];
        let Scratch { mult, back, delta, gather, t, acc } = s;
        let (mult, delta) = (&*mult, &*delta);
        let back = &mut back[p];
        let layers = self.chain.layers();
        let depth = layers.len();
        let d = self.chain.n_inputs();
        let levels = &plan.levels;
        if depth == 1 {
            // One layer: C_b[j, i] = m_b[j] W[j, i].
            let mult = &mult[0];
            for g in &levels[0] {
                for &j in &g.outputs {
                    let mj = &mult[j * n..(j + 1) * n];
                    for &i in &g.support {
                        let di = &delta[i * n..(i + 1) * n];
                        phi[j * d + i] += layers[0].weight(j, i) * dot(mj, di);
                    }
                }
            }
            return;
        }

        // Stacked backward buffers for levels 0..depth-2 (level 0 only with two layers: deeper
        // chains contract level 1 with the inputs directly).
        back.resize_with(depth - 1, Vec::new);
        for (l, groups) in levels[..depth - 1].iter().enumerate() {
            if l == 0 && depth > 2 {
                continue;
            }
            back[l].resize_with(groups.len(), Vec::new);
            for (g, grp) in groups.iter().enumerate() {
                back[l][g].resize(n * grp.outputs.len() * grp.support.len(), 0.0);
            }
        }

        // Top: R^{L-2}_j = (diag(m^L_j) M^{L-1}[:, S] diag(W_L[j, S])) W_{L-1}[S, S'], every output
        // of the group stacked into one product that writes the parent's rows of those outputs.
        let top_level = depth - 1;
        let out_act = layers[depth - 1].activation();
        for grp in &levels[top_level] {
            let below = &mult[top_level - 1];
            let (nj, sl) = (grp.outputs.len(), grp.support.len());
            let lhs = grown(gather, nj * n * sl);
            for (c, &u) in grp.support.iter().enumerate() {
                let m = &below[u * n..(u + 1) * n];
                for (k, &j) in grp.outputs.iter().enumerate() {
                    let dst = &mut lhs[(c * nj + k) * n..(c * nj + k + 1) * n];
                    let w = grp.w_last[k * sl + c];
                    if out_act == Activation::Identity {
                        dst.iter_mut().zip(m).for_each(|(v, m)| *v = m * w);
                    } else {
                        let mj = &mult[depth - 1][j * n..(j + 1) * n];
                        dst.iter_mut().zip(m).zip(mj).for_each(|((v, m), mj)| *v = m * w * mj);
                    }
                }
            }
            let lhs = MatRef::from_column_major_slice(lhs, nj * n, sl);
            let parent = &levels[top_level - 1][grp.parent];
            let pw = parent.support.len();
            let pbuf = &mut back[top_level - 1][grp.parent];
            let mut pmat = MatMut::from_column_major_slice_mut(pbuf, n * parent.outputs.len(), pw);
            let dst = pmat.as_mut().submatrix_mut(grp.parent_offset * n, 0, nj * n, pw);
            matmul(dst, Accum::Replace, lhs, grp.w_sub.as_ref(), 1.0, Par::Seq);
        }

        // Middle levels: R^{l-1} = (R^l (.) M^l[:, S]) W_l[S, S'], for l = L-2 down to 2.
        for l in (2..top_level).rev() {
            let (below, here) = back.split_at_mut(l);
            for (g, grp) in levels[l].iter().enumerate() {
                let rows_here = n * grp.outputs.len();
                let buf = &mut here[0][g];
                apply_multipliers(layers[l - 1].activation(), &mult[l - 1], &grp.support, n, buf);
                let lhs = MatRef::from_column_major_slice(buf, rows_here, grp.support.len());
                let parent = &levels[l - 1][grp.parent];
                let mut pmat = MatMut::from_column_major_slice_mut(
                    &mut below[l - 1][grp.parent],
                    n * parent.outputs.len(),
                    parent.support.len(),
                );
                let dst = pmat.as_mut().submatrix_mut(grp.parent_offset * n, 0, rows_here, parent.support.len());
                matmul(dst, Accum::Replace, lhs, grp.w_sub.as_ref(), 1.0, Par::Seq);
            }
        }

        if top_level == 1 {
            // Two layers: the top step wrote R^0; phi_j[i] += sum_b (x_i - b_i) R^0_j[b, i].
            for (g, grp) in levels[0].iter().enumerate() {
                let buf = &back[0][g];
                let rows_here = n * grp.outputs.len();
                for (k, &i) in grp.support.iter().enumerate() {
                    let di = &delta[i * n..(i + 1) * n];
                    let col = &buf[k * rows_here..(k + 1) * rows_here];
                    for (p, &j) in grp.outputs.iter().enumerate() {
                        phi[j * d + i] += dot(&col[p * n..(p + 1) * n], di);
                    }
                }
            }
            return;
        }

        // Level 1 to the inputs, contracted over the block first:
        //   phi_j[i] += sum_h W_1[h, i] T_j[h, i],  T_j = (R^1_j (.) M^1)^T (x - b).
        // T is one product with the block's background rows as the inner dimension, and the stacked
        // buffer, read row-major, is exactly the (unit, output) x row matrix it needs.
        for (g, grp) in levels[1].iter().enumerate() {
            let nj = grp.outputs.len();
            let buf = &mut back[1][g];
            apply_multipliers(layers[0].activation(), &mult[0], &grp.support, n, buf);
            let x_mat = MatRef::from_row_major_slice(buf, grp.support.len() * nj, n);
            let parent = &levels[0][grp.parent];
            let s0 = &parent.support;
            let delta_mat = match parent.contiguous {
                Some(c) => MatRef::from_column_major_slice(&delta[c * n..(c + s0.len()) * n], n, s0.len()),
                None => {
                    let g = grown(gather, n * s0.len());
                    for (k, &u) in s0.iter().enumerate() {
                        g[k * n..(k + 1) * n].copy_from_slice(&delta[u * n..(u + 1) * n]);
                    }
                    MatRef::from_column_major_slice(g, n, s0.len())
                }
            };
            let t_rows = grp.support.len() * nj;
            let t = grown(t, t_rows * s0.len());
            matmul(
                MatMut::from_column_major_slice_mut(t, t_rows, s0.len()),
                Accum::Replace,
                x_mat,
                delta_mat,
                1.0,
                Par::Seq,
            );
            let acc = grown(acc, nj);
            for (c, &i) in s0.iter().enumerate() {
                contract(&t[c * t_rows..(c + 1) * t_rows], grp.w_sub.col_as_slice(c), acc);
                for (k, &j) in grp.outputs.iter().enumerate() {
                    phi[j * d + i] += acc[k];
                }
            }
        }
    }
}

/// The first `len` elements of `v`, which grows (zero-filled) when shorter: buffers of the
/// plans' different sizes are reused without being cleared.
fn grown(v: &mut Vec<f64>, len: usize) -> &mut [f64] {
    if v.len() < len {
        v.resize(len, 0.0);
    }
    &mut v[..len]
}

simd::multiversion! {
    /// `acc[p] = sum_h w[h] t[h * |J| + p]`: one input column of `T` contracted with `W_1`.
    fn contract(t: &[f64], w: &[f64], acc: &mut [f64]) {
        acc.fill(0.0);
        for (th, &wh) in t.chunks_exact(acc.len()).zip(w) {
            acc.iter_mut().zip(th).for_each(|(a, v)| *a += wh * v);
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Four partial sums: lets the compiler vectorise without reassociating one long sum.
    let mut acc = [0.0f64; 4];
    let (ca, ra) = a.split_at(a.len() / 4 * 4);
    let (cb, rb) = b.split_at(ca.len());
    for (x, y) in ca.chunks_exact(4).zip(cb.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}
