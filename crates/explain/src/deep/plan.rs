//! The sparsity plan: which outputs depend on which units at every layer, grouped so that the
//! outputs reading the same units are one stacked matrix, with the weight blocks of the products.

use crate::model::{DenseChain, DenseLayer};
use faer::Mat;

/// Outputs that depend on the same units of one layer, processed as one stacked matrix.
#[derive(Debug)]
pub(super) struct Group {
    /// The outputs, in the order of their row blocks.
    pub(super) outputs: Vec<usize>,
    /// The units of this level the outputs depend on (sorted).
    pub(super) support: Vec<usize>,
    /// `Some(start)` when `support` is the contiguous range `start..start + len`.
    pub(super) contiguous: Option<usize>,
    /// The group one level down that these outputs join.
    pub(super) parent: usize,
    /// Where this group's outputs start among the parent's outputs.
    pub(super) parent_offset: usize,
    /// Level >= 1: `W_l[support, parent support]` (`|S| x |S'|`).
    pub(super) w_sub: Mat<f64>,
    /// Top level: the last layer's weights `W_L[j, S]` of each output `j`, `|J| x |S|` row-major.
    pub(super) w_last: Vec<f64>,
}

/// Which outputs depend on which units at every level (level 0 is the input, level `l` the output
/// of layer `l`), built once per chain.
#[derive(Debug)]
pub(super) struct Plan {
    pub(super) levels: Vec<Vec<Group>>,
}

fn support_of(layer: &DenseLayer, rows: &[usize]) -> Vec<usize> {
    let mut used = vec![false; layer.inputs()];
    for &r in rows {
        for (i, u) in used.iter_mut().enumerate() {
            *u |= layer.weight(r, i) != 0.0;
        }
    }
    used.iter().enumerate().filter(|(_, u)| **u).map(|(i, _)| i).collect()
}

fn contiguous_start(s: &[usize]) -> Option<usize> {
    let first = *s.first()?;
    s.iter().enumerate().all(|(k, &v)| v == first + k).then_some(first)
}

fn submatrix(layer: &DenseLayer, rows: &[usize], cols: &[usize]) -> Mat<f64> {
    Mat::from_fn(rows.len(), cols.len(), |r, c| layer.weight(rows[r], cols[c]))
}

/// The outputs of `chain` grouped by the units of the last layer's input they read (outputs that
/// read none are constant and left out).
pub(super) fn top_groups(chain: &DenseChain) -> Vec<Vec<usize>> {
    let last = chain.layers().last().expect("non-empty chain");
    let mut groups: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    for j in 0..last.outputs() {
        let support = support_of(last, &[j]);
        if support.is_empty() {
            continue;
        }
        match groups.iter_mut().find(|(s, _)| *s == support) {
            Some((_, outputs)) => outputs.push(j),
            None => groups.push((support, vec![j])),
        }
    }
    groups.into_iter().map(|(_, outputs)| outputs).collect()
}

impl Plan {
    /// The plan for `outputs` of `chain` alone.
    pub(super) fn new(chain: &DenseChain, outputs: &[usize]) -> Self {
        let layers = chain.layers();
        let depth = layers.len();
        let last = &layers[depth - 1];
        let mut levels: Vec<Vec<Group>> = (0..depth).map(|_| Vec::new()).collect();
        // Top level (depth - 1): outputs grouped by the units of the last layer's input they read.
        for &j in outputs {
            let support = support_of(last, &[j]);
            if support.is_empty() {
                continue; // a constant output: all its attributions are zero
            }
            match levels[depth - 1].iter_mut().find(|g| g.support == support) {
                Some(g) => g.outputs.push(j),
                None => levels[depth - 1].push(Group::new(vec![j], support)),
            }
        }
        // Lower levels: a group's parent support is what its units read through the layer below;
        // groups with equal parent supports merge.
        for l in (0..depth - 1).rev() {
            let layer = &layers[l]; // maps level l to level l + 1
            let (below, above) = levels.split_at_mut(l + 1);
            for g in above[0].iter_mut() {
                let support = support_of(layer, &g.support);
                let dst = &mut below[l];
                let p = match dst.iter().position(|p| p.support == support) {
                    Some(p) => p,
                    None => {
                        dst.push(Group::new(Vec::new(), support));
                        dst.len() - 1
                    }
                };
                g.parent = p;
                g.parent_offset = dst[p].outputs.len();
                dst[p].outputs.extend_from_slice(&g.outputs);
            }
        }
        // Weight blocks for the products.
        for l in 1..depth {
            let (below, above) = levels.split_at_mut(l);
            for g in above[0].iter_mut() {
                let parent_support = &below[l - 1][g.parent].support;
                g.w_sub = submatrix(&layers[l - 1], &g.support, parent_support);
                if l == depth - 1 {
                    g.w_last =
                        g.outputs.iter().flat_map(|&j| g.support.iter().map(move |&u| last.weight(j, u))).collect();
                }
            }
        }
        Self { levels }
    }
}

impl Group {
    fn new(outputs: Vec<usize>, support: Vec<usize>) -> Self {
        let contiguous = contiguous_start(&support);
        Self { outputs, support, contiguous, parent: 0, parent_offset: 0, w_sub: Mat::new(), w_last: Vec::new() }
    }
}
