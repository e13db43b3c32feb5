//! A plain row-major matrix of `f64`: the rows to explain, the background sample, model outputs.

use crate::error::{ExplainError, Result};
use rand::SeedableRng;
use rand::seq::index;
use rand_chacha::ChaCha8Rng;

/// A dense row-major `rows x cols` matrix of `f64`, one sample per row.
///
/// The explainers take their rows and their background sample as a `Matrix`; it is deliberately
/// tiny so that callers are not tied to a linear-algebra crate.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Matrix {
    /// Wraps `data` (row-major, `rows * cols` values).
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Self> {
        let expected = rows
            .checked_mul(cols)
            .ok_or_else(|| ExplainError::InvalidArgument(format!("matrix shape {rows} x {cols} overflows")))?;
        if data.len() != expected {
            return Err(ExplainError::LengthMismatch {
                what: format!("matrix data ({rows} x {cols})"),
                expected,
                got: data.len(),
            });
        }
        Ok(Self { rows, cols, data })
    }

    /// Converts `f32` data (as a Burn tensor or a Parquet column gives it) losslessly to `f64`.
    pub fn from_f32(rows: usize, cols: usize, data: &[f32]) -> Result<Self> {
        Self::new(rows, cols, data.iter().map(|&v| f64::from(v)).collect())
    }

    /// A matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }

    /// Builds a matrix from equally long rows.
    pub fn from_rows<R: AsRef<[f64]>>(rows: &[R]) -> Result<Self> {
        let cols = rows.first().map_or(0, |r| r.as_ref().len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for (i, r) in rows.iter().enumerate() {
            let r = r.as_ref();
            if r.len() != cols {
                return Err(ExplainError::LengthMismatch {
                    what: format!("row {i} of the matrix"),
                    expected: cols,
                    got: r.len(),
                });
            }
            data.extend_from_slice(r);
        }
        Ok(Self { rows: rows.len(), cols, data })
    }

    /// Number of rows (samples).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (features).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row `i` as a slice. Panics if `i >= rows()`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// The element at row `i`, column `j`. Panics if out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        assert!(j < self.cols, "column {j} out of range ({} columns)", self.cols);
        self.data[i * self.cols + j]
    }

    /// Column `j` copied out (one value per row).
    pub fn column(&self, j: usize) -> Vec<f64> {
        assert!(j < self.cols, "column {j} out of range ({} columns)", self.cols);
        (0..self.rows).map(|i| self.data[i * self.cols + j]).collect()
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// Consumes the matrix, returning its row-major values.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }

    /// The rows at `indices`, in that order.
    pub fn select_rows(&self, indices: &[usize]) -> Result<Self> {
        let mut data = Vec::with_capacity(indices.len() * self.cols);
        for &i in indices {
            if i >= self.rows {
                return Err(ExplainError::IndexOutOfRange { what: "row", index: i, len: self.rows });
            }
            data.extend_from_slice(self.row(i));
        }
        Ok(Self { rows: indices.len(), cols: self.cols, data })
    }

    /// `n` distinct rows drawn uniformly without replacement (all rows, in order, if `n >= rows()`),
    /// as `shap.sample` draws a background; the same seed always gives the same rows.
    pub fn sample_rows(&self, n: usize, seed: u64) -> Self {
        if n >= self.rows {
            return self.clone();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut picked = index::sample(&mut rng, self.rows, n).into_vec();
        // Sorted, so the sample keeps the data's order and does not depend on the draw order.
        picked.sort_unstable();
        self.select_rows(&picked).expect("sampled indices are in range")
    }

    pub(crate) fn check_finite(&self, what: &'static str) -> Result<()> {
        crate::error::check_finite(|| what.to_string(), &self.data)
    }
}
