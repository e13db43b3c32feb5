//! The attribution tensor and its aggregates: mean-|phi| heat maps, agreement between methods.

use crate::error::{ExplainError, Result};
use crate::matrix::Matrix;
use crate::stats::{pearson, spearman};
use std::ops::Range;

/// Attributions of every row, input and output: a `[rows x inputs x outputs]` tensor, with the
/// base values (mean model output over the background) and the predictions they explain.
///
/// For every row and output, `sum_i phi[row, i, output] = prediction - base_value` (up to the
/// method's rounding; see [`Attributions::efficiency_gap`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Attributions {
    rows: usize,
    inputs: usize,
    outputs: usize,
    values: Vec<f64>,
    base_values: Vec<f64>,
    predictions: Vec<f64>,
}

impl Attributions {
    /// Assembles a tensor from one `([input][output] values, [output] prediction)` pair per row.
    pub(crate) fn from_rows(
        inputs: usize,
        outputs: usize,
        per_row: Vec<(Vec<f64>, Vec<f64>)>,
        base_values: Vec<f64>,
    ) -> Result<Self> {
        let rows = per_row.len();
        let mut values = Vec::with_capacity(rows * inputs * outputs);
        let mut predictions = Vec::with_capacity(rows * outputs);
        for (v, p) in per_row {
            values.extend_from_slice(&v);
            predictions.extend_from_slice(&p);
        }
        Attributions::new(rows, inputs, outputs, values, base_values, predictions)
    }

    /// Assembles a tensor: `values` is `[row][input][output]`, `base_values` has one value per
    /// output, `predictions` is `[row][output]`.
    pub fn new(
        rows: usize,
        inputs: usize,
        outputs: usize,
        values: Vec<f64>,
        base_values: Vec<f64>,
        predictions: Vec<f64>,
    ) -> Result<Self> {
        let check = |what: &str, expected: usize, got: usize| {
            if expected == got {
                Ok(())
            } else {
                Err(ExplainError::LengthMismatch { what: what.to_string(), expected, got })
            }
        };
        check("attribution values", rows * inputs * outputs, values.len())?;
        check("base values", outputs, base_values.len())?;
        check("predictions", rows * outputs, predictions.len())?;
        Ok(Self { rows, inputs, outputs, values, base_values, predictions })
    }

    /// Number of explained rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of input features.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Number of model outputs.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// The attribution of `input` to `output` for `row`.
    pub fn get(&self, row: usize, input: usize, output: usize) -> f64 {
        assert!(row < self.rows && input < self.inputs && output < self.outputs, "index out of range");
        self.values[(row * self.inputs + input) * self.outputs + output]
    }

    /// All values, `[row][input][output]`.
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    /// One row's attributions, `[input][output]`.
    pub fn row(&self, row: usize) -> &[f64] {
        let s = self.inputs * self.outputs;
        &self.values[row * s..(row + 1) * s]
    }

    /// Mean model output over the background, per output.
    pub fn base_values(&self) -> &[f64] {
        &self.base_values
    }

    /// Model outputs of the explained rows, `[row][output]`.
    pub fn predictions(&self) -> &[f64] {
        &self.predictions
    }

    /// The contributions of `input` to `output` over all rows (the y values of a dependence plot).
    pub fn contributions(&self, input: usize, output: usize) -> Result<Vec<f64>> {
        self.check_pair(input, output)?;
        Ok((0..self.rows).map(|r| self.get(r, input, output)).collect())
    }

    pub(crate) fn check_pair(&self, input: usize, output: usize) -> Result<()> {
        if input >= self.inputs {
            return Err(ExplainError::IndexOutOfRange { what: "input", index: input, len: self.inputs });
        }
        if output >= self.outputs {
            return Err(ExplainError::IndexOutOfRange { what: "output", index: output, len: self.outputs });
        }
        Ok(())
    }

    /// The largest `|sum_i phi - (prediction - base value)|` over rows and outputs, divided by
    /// `max(1, |prediction|, |base value|)`: how far the tensor is from the efficiency property.
    pub fn efficiency_gap(&self) -> f64 {
        let mut worst = 0.0f64;
        for r in 0..self.rows {
            for j in 0..self.outputs {
                let s: f64 = (0..self.inputs).map(|i| self.get(r, i, j)).sum();
                let (f, b) = (self.predictions[r * self.outputs + j], self.base_values[j]);
                let scale = 1.0f64.max(f.abs()).max(b.abs());
                worst = worst.max((s - (f - b)).abs() / scale);
            }
        }
        worst
    }

    /// The largest absolute difference to another tensor of the same shape.
    pub fn max_abs_diff(&self, other: &Attributions) -> Result<f64> {
        self.same_shape(other)?;
        Ok(self.values.iter().zip(&other.values).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
    }

    /// The largest absolute value in the tensor.
    pub fn max_abs(&self) -> f64 {
        self.values.iter().map(|v| v.abs()).fold(0.0, f64::max)
    }

    fn same_shape(&self, other: &Attributions) -> Result<()> {
        if (self.rows, self.inputs, self.outputs) != (other.rows, other.inputs, other.outputs) {
            return Err(ExplainError::ShapeMismatch {
                what: "attribution tensors",
                left: format!("{} x {} x {}", self.rows, self.inputs, self.outputs),
                right: format!("{} x {} x {}", other.rows, other.inputs, other.outputs),
            });
        }
        Ok(())
    }

    /// Mean |phi| over rows for every input and output (Fig. 5.4's heat map), with generic names
    /// (`x0..`, `y0..`) until [`HeatMap::with_names`] gives real ones.
    pub fn mean_abs(&self) -> HeatMap {
        let mut v = vec![0.0; self.inputs * self.outputs];
        for r in 0..self.rows {
            for (acc, x) in v.iter_mut().zip(self.row(r)) {
                *acc += x.abs();
            }
        }
        let n = self.rows.max(1) as f64;
        v.iter_mut().for_each(|x| *x /= n);
        HeatMap { values: v, names: FeatureNames::generic(self.inputs, self.outputs) }
    }

    /// Statistics of one value-vs-contribution pair; `values` are the explained rows' inputs.
    pub fn dependence(&self, values: &Matrix, input: usize, output: usize) -> Result<DependenceStats> {
        self.check_pair(input, output)?;
        if values.rows() != self.rows || values.cols() != self.inputs {
            return Err(ExplainError::ShapeMismatch {
                what: "explained rows and attributions",
                left: format!("{} x {}", values.rows(), values.cols()),
                right: format!("{} x {}", self.rows, self.inputs),
            });
        }
        let x = values.column(input);
        let y = self.contributions(input, output)?;
        let mean_abs = y.iter().map(|v| v.abs()).sum::<f64>() / y.len().max(1) as f64;
        Ok(DependenceStats { input, output, pearson: pearson(&x, &y), spearman: spearman(&x, &y), mean_abs })
    }
}

/// Correlation of a feature's value with its contribution to one output (one panel of Fig. 5.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DependenceStats {
    /// The input feature.
    pub input: usize,
    /// The output.
    pub output: usize,
    /// Pearson's r between the input's values and its contributions.
    pub pearson: f64,
    /// Spearman's rank correlation between them.
    pub spearman: f64,
    /// Mean |contribution| (the pair's heat-map cell).
    pub mean_abs: f64,
}

/// Names of a model's inputs and outputs, used to label figures.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureNames {
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl FeatureNames {
    /// Names from lists of input and output names.
    pub fn new<I: Into<String>, O: Into<String>>(
        inputs: impl IntoIterator<Item = I>,
        outputs: impl IntoIterator<Item = O>,
    ) -> Self {
        Self {
            inputs: inputs.into_iter().map(Into::into).collect(),
            outputs: outputs.into_iter().map(Into::into).collect(),
        }
    }

    /// `x0, x1, ...` and `y0, y1, ...`.
    pub fn generic(inputs: usize, outputs: usize) -> Self {
        Self::new((0..inputs).map(|i| format!("x{i}")), (0..outputs).map(|j| format!("y{j}")))
    }

    /// Input names.
    pub fn inputs(&self) -> &[String] {
        &self.inputs
    }

    /// Output names.
    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }

    pub(crate) fn check(&self, inputs: usize, outputs: usize) -> Result<()> {
        if self.inputs.len() != inputs {
            return Err(ExplainError::LengthMismatch {
                what: "input names".into(),
                expected: inputs,
                got: self.inputs.len(),
            });
        }
        if self.outputs.len() != outputs {
            return Err(ExplainError::LengthMismatch {
                what: "output names".into(),
                expected: outputs,
                got: self.outputs.len(),
            });
        }
        Ok(())
    }
}

/// A labelled `[inputs x outputs]` matrix of mean |phi| (Figs. 5.2 and 5.4).
#[derive(Debug, Clone, PartialEq)]
pub struct HeatMap {
    values: Vec<f64>,
    names: FeatureNames,
}

impl HeatMap {
    /// A heat map from `[input][output]` values and the names of both axes.
    pub fn new(values: Vec<f64>, names: FeatureNames) -> Result<Self> {
        let (i, o) = (names.inputs.len(), names.outputs.len());
        if values.len() != i * o {
            return Err(ExplainError::LengthMismatch {
                what: format!("heat map values ({i} x {o})"),
                expected: i * o,
                got: values.len(),
            });
        }
        crate::error::check_finite(|| "heat map values".into(), &values)?;
        Ok(Self { values, names })
    }

    /// The same values under other names (lengths must match).
    pub fn with_names(self, names: FeatureNames) -> Result<Self> {
        names.check(self.inputs(), self.outputs())?;
        Ok(Self { values: self.values, names })
    }

    /// Number of inputs (rows of the map).
    pub fn inputs(&self) -> usize {
        self.names.inputs.len()
    }

    /// Number of outputs (columns of the map).
    pub fn outputs(&self) -> usize {
        self.names.outputs.len()
    }

    /// The value for `input` and `output`.
    pub fn get(&self, input: usize, output: usize) -> f64 {
        assert!(input < self.inputs() && output < self.outputs(), "index out of range");
        self.values[input * self.outputs() + output]
    }

    /// All values, `[input][output]`.
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    /// The axis labels.
    pub fn names(&self) -> &FeatureNames {
        &self.names
    }

    /// The largest value.
    pub fn max(&self) -> f64 {
        self.values.iter().copied().fold(0.0, f64::max)
    }

    /// The sub-map of some inputs and outputs (Fig. 5.2 crops Fig. 5.4 to the action inputs).
    pub fn crop(&self, inputs: Range<usize>, outputs: Range<usize>) -> Result<Self> {
        for (what, r, len) in [("input", &inputs, self.inputs()), ("output", &outputs, self.outputs())] {
            if r.start >= r.end || r.end > len {
                return Err(ExplainError::InvalidArgument(format!(
                    "{what} range {}..{} is empty or exceeds the {len} {what}s",
                    r.start, r.end
                )));
            }
        }
        let mut values = Vec::with_capacity(inputs.len() * outputs.len());
        for i in inputs.clone() {
            values
                .extend_from_slice(&self.values[i * self.outputs() + outputs.start..i * self.outputs() + outputs.end]);
        }
        let names =
            FeatureNames { inputs: self.names.inputs[inputs].to_vec(), outputs: self.names.outputs[outputs].to_vec() };
        Ok(Self { values, names })
    }

    /// The sub-map of some inputs, all outputs.
    pub fn crop_inputs(&self, inputs: Range<usize>) -> Result<Self> {
        self.crop(inputs, 0..self.outputs())
    }
}

/// How closely two heat maps agree (e.g. DeepSHAP's and KernelSHAP's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Spearman's rank correlation of the cells: 1 when both rank every input-output pair alike.
    pub spearman: f64,
    /// Pearson's correlation of the cells.
    pub pearson: f64,
    /// The largest absolute cell difference.
    pub max_abs_diff: f64,
    /// `max_abs_diff` divided by the larger of the two maps' maxima.
    pub max_rel_diff: f64,
}

/// Compares two heat maps of the same shape cell by cell.
pub fn heat_map_agreement(a: &HeatMap, b: &HeatMap) -> Result<Agreement> {
    if (a.inputs(), a.outputs()) != (b.inputs(), b.outputs()) {
        return Err(ExplainError::ShapeMismatch {
            what: "heat maps",
            left: format!("{} x {}", a.inputs(), a.outputs()),
            right: format!("{} x {}", b.inputs(), b.outputs()),
        });
    }
    let max_abs_diff = a.values.iter().zip(&b.values).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let scale = a.max().max(b.max());
    Ok(Agreement {
        spearman: spearman(&a.values, &b.values),
        pearson: pearson(&a.values, &b.values),
        max_abs_diff,
        max_rel_diff: if scale > 0.0 { max_abs_diff / scale } else { 0.0 },
    })
}
