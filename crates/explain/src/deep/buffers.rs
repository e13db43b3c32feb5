//! The explainer's buffers: column-major storage of the background's activations, and the
//! per-thread scratch of one block of background rows.

use faer::{MatMut, MatRef};

/// Column-major `rows x cols` storage whose columns are contiguous (faer's own `Mat` may pad them).
#[derive(Debug, Clone, Default)]
pub(super) struct ColMajor {
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) data: Vec<f64>,
}

impl ColMajor {
    pub(super) fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }
    pub(super) fn col(&self, c: usize) -> &[f64] {
        &self.data[c * self.rows..(c + 1) * self.rows]
    }
    pub(super) fn as_ref(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.data, self.rows, self.cols)
    }
    pub(super) fn as_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_column_major_slice_mut(&mut self.data, self.rows, self.cols)
    }
}

/// Per-thread buffers for one block of background rows.
#[derive(Debug, Default)]
pub(super) struct Scratch {
    /// Multipliers of each layer's units, `n x width` column-major (index `l - 1` for layer `l`).
    pub(super) mult: Vec<Vec<f64>>,
    /// Per plan, level and group: the stacked backward matrices, `(n * |J|) x |S|` column-major.
    pub(super) back: Vec<Vec<Vec<Vec<f64>>>>,
    /// `x - b` for the block, `n x inputs` column-major.
    pub(super) delta: Vec<f64>,
    /// Gathered columns when a support is not contiguous.
    pub(super) gather: Vec<f64>,
    /// `T = (R^1 (.) M^1)^T (x - b)`, `(|S1| * |J|) x |S0|` column-major.
    pub(super) t: Vec<f64>,
    /// One input's attributions for a group's outputs.
    pub(super) acc: Vec<f64>,
}
