//! In-memory views of the data: episodes (exact f64), transitions and trajectories (dense f32 for
//! models), normalisation statistics.

use crate::error::{DatasetError, Result};
use causarm_layout::{FeatureKind, Layout, feature_error};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// A dense row-major `f32` matrix.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    /// A matrix over `data` (row-major, `rows * cols` values).
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != rows * cols {
            return Err(DatasetError::InvalidArgument(format!("{} values for a {rows} x {cols} matrix", data.len())));
        }
        Ok(Matrix { rows, cols, data })
    }

    /// An empty matrix with `cols` columns.
    pub fn empty(cols: usize) -> Self {
        Matrix { rows: 0, cols, data: Vec::new() }
    }

    pub(crate) fn with_capacity(cols: usize, rows: usize) -> Self {
        Matrix { rows: 0, cols, data: Vec::with_capacity(rows * cols) }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The values, row-major.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// A copy of the columns in `range` (e.g. a layout group's [`Layout::state_range`]).
    pub fn columns(&self, range: Range<usize>) -> Matrix {
        assert!(range.end <= self.cols, "columns {range:?} of a {}-column matrix", self.cols);
        let mut data = Vec::with_capacity(self.rows * range.len());
        for r in 0..self.rows {
            data.extend_from_slice(&self.row(r)[range.clone()]);
        }
        Matrix { rows: self.rows, cols: range.len(), data }
    }

    /// A copy of the given rows, in the given order.
    pub fn select_rows(&self, rows: &[usize]) -> Matrix {
        let mut data = Vec::with_capacity(rows.len() * self.cols);
        for &r in rows {
            data.extend_from_slice(self.row(r));
        }
        Matrix { rows: rows.len(), cols: self.cols, data }
    }

    pub(crate) fn push_row(&mut self, row: impl IntoIterator<Item = f32>) {
        let before = self.data.len();
        self.data.extend(row);
        debug_assert_eq!(self.data.len() - before, self.cols);
        self.rows += 1;
    }

    pub(crate) fn push_f64_row(&mut self, row: &[f64]) {
        // The narrowing to f32 is the views' documented precision; the file keeps f64.
        self.push_row(row.iter().map(|&v| v as f32));
    }

    fn append(&mut self, other: &Matrix) {
        assert_eq!(self.cols, other.cols);
        self.data.extend_from_slice(&other.data);
        self.rows += other.rows;
    }
}

/// One episode exactly as stored: `rows` states, and one action and one command for each state but
/// the last, all `f64`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The episode id.
    pub id: u64,
    /// `rows x state_dim` states.
    pub states: Vec<f64>,
    /// `(rows - 1) x action_dim` actions; action `t` was taken in state `t`.
    pub actions: Vec<f64>,
    /// `(rows - 1) x command_dim` commands.
    pub commands: Vec<f64>,
}

impl Episode {
    /// Number of recorded states, given the state dimension.
    pub fn rows(&self, state_dim: usize) -> usize {
        self.states.len() / state_dim.max(1)
    }
}

/// Transitions `(s(t), a(t), s(t+1))` as dense `f32` matrices with one row per transition. No
/// transition crosses an episode: the last state of an episode only appears as a next state.
#[derive(Debug, Clone, PartialEq)]
pub struct Transitions {
    /// The layout the columns follow (for group slicing).
    pub layout: Layout,
    /// `s(t)`, `n x state_dim`.
    pub states: Matrix,
    /// `a(t)`, `n x action_dim`.
    pub actions: Matrix,
    /// `s(t+1)`, `n x state_dim`.
    pub next_states: Matrix,
    /// Each transition's episode id.
    pub episode: Vec<u64>,
    /// Each transition's step `t`.
    pub step: Vec<u32>,
}

impl Transitions {
    /// No transitions, for `layout`.
    pub fn empty(layout: Layout) -> Self {
        Self::with_capacity(layout, 0)
    }

    pub(crate) fn with_capacity(layout: Layout, n: usize) -> Self {
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        Transitions {
            layout,
            states: Matrix::with_capacity(sd, n),
            actions: Matrix::with_capacity(ad, n),
            next_states: Matrix::with_capacity(sd, n),
            episode: Vec::with_capacity(n),
            step: Vec::with_capacity(n),
        }
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    /// The `s(t)` columns of a state group, e.g. [`causarm_layout::groups::JOINTS`]; a group the
    /// layout lacks is an error naming it.
    pub fn state_group(&self, group: &str) -> Result<Matrix, causarm_layout::LayoutError> {
        self.layout.require_state(group).map(|(_, r)| self.states.columns(r))
    }

    /// The `s(t+1)` columns of a state group (a model head's target).
    pub fn next_state_group(&self, group: &str) -> Result<Matrix, causarm_layout::LayoutError> {
        self.layout.require_state(group).map(|(_, r)| self.next_states.columns(r))
    }

    /// The `a(t)` columns of an action group.
    pub fn action_group(&self, group: &str) -> Result<Matrix, causarm_layout::LayoutError> {
        self.layout.require_action(group).map(|(_, r)| self.actions.columns(r))
    }

    /// The given transitions, in the given order (e.g. a [`crate::Fold`]'s `train` indices).
    pub fn select(&self, rows: &[usize]) -> Transitions {
        Transitions {
            layout: self.layout.clone(),
            states: self.states.select_rows(rows),
            actions: self.actions.select_rows(rows),
            next_states: self.next_states.select_rows(rows),
            episode: rows.iter().map(|&r| self.episode[r]).collect(),
            step: rows.iter().map(|&r| self.step[r]).collect(),
        }
    }

    /// Appends another set of transitions of the same layout.
    pub fn append(&mut self, other: &Transitions) {
        assert_eq!(self.layout, other.layout, "appending transitions of another layout");
        self.states.append(&other.states);
        self.actions.append(&other.actions);
        self.next_states.append(&other.next_states);
        self.episode.extend_from_slice(&other.episode);
        self.step.extend_from_slice(&other.step);
    }

    /// Folds by whole episodes: see [`crate::episode_folds`].
    pub fn episode_folds(&self, k: usize, seed: u64) -> Result<Vec<crate::Fold>> {
        crate::folds::transition_episode_folds(&self.episode, k, seed)
    }

    /// Folds by contiguous blocks of transitions (for one long run): see [`crate::block_folds`].
    pub fn block_folds(&self, k: usize, gap: usize) -> Result<Vec<crate::Fold>> {
        crate::folds::block_folds(self.len(), k, gap)
    }
}

/// One episode as dense `f32` matrices: `T + 1` states and `T` actions.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The episode id.
    pub episode: u64,
    /// `(T + 1) x state_dim` states.
    pub states: Matrix,
    /// `T x action_dim` actions; action `t` was taken in state `t`.
    pub actions: Matrix,
}

impl Trajectory {
    pub(crate) fn from_episode(e: &Episode, layout: &Layout) -> Self {
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        let to32 = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Trajectory {
            episode: e.id,
            states: Matrix { rows: e.states.len() / sd, cols: sd, data: to32(&e.states) },
            actions: Matrix { rows: e.actions.len() / ad, cols: ad, data: to32(&e.actions) },
        }
    }
}

/// The std given to a column whose std is below it (e.g. a gripper that never moves, a fixed
/// colour): such a column is centred but not blown up by dividing by ~0.
pub const DEFAULT_STD_FLOOR: f64 = 1e-3;

/// Per-column mean and standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    /// Column names, in order.
    pub columns: Vec<String>,
    /// Means.
    pub mean: Vec<f64>,
    /// Population standard deviations, floored.
    pub std: Vec<f64>,
    /// Number of samples seen.
    pub count: u64,
}

impl NormStats {
    /// `(x - mean) / std`, in place, for a row-major buffer of rows of this width.
    pub fn normalise(&self, data: &mut [f32]) {
        let d = self.mean.len();
        for row in data.chunks_exact_mut(d) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = ((*x as f64 - m) / s) as f32;
            }
        }
    }

    /// `x * std + mean`, in place: the inverse of [`NormStats::normalise`].
    pub fn denormalise(&self, data: &mut [f32]) {
        let d = self.mean.len();
        for row in data.chunks_exact_mut(d) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x as f64 * s + m) as f32;
            }
        }
    }
}

/// A streaming mean/variance accumulator (Welford), one per column: constant memory, and stable
/// where the naive sum of squares cancels.
#[derive(Debug, Clone, PartialEq)]
pub struct RunningStats {
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl RunningStats {
    /// An accumulator for `dim` columns.
    pub fn new(dim: usize) -> Self {
        RunningStats { count: 0, mean: vec![0.0; dim], m2: vec![0.0; dim] }
    }

    /// Adds one sample (one row).
    pub fn push(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.mean.len());
        self.count += 1;
        let n = self.count as f64;
        for ((x, m), m2) in row.iter().zip(&mut self.mean).zip(&mut self.m2) {
            let d = x - *m;
            *m += d / n;
            *m2 += d * (x - *m);
        }
    }

    /// Samples seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The statistics, with every std at least `std_floor`. With no sample, means are 0 and stds 1.
    pub fn finish(&self, columns: Vec<String>, std_floor: f64) -> NormStats {
        let std = self
            .m2
            .iter()
            .map(|m2| if self.count == 0 { 1.0 } else { (m2 / self.count as f64).sqrt().max(std_floor) })
            .collect();
        NormStats { columns, mean: self.mean.clone(), std, count: self.count }
    }
}

/// Normalisation statistics of a dataset's transitions, computed from the stored `f64` values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetStats {
    /// Of `s(t)` over all transitions.
    pub state: NormStats,
    /// Of `a(t)` over all transitions.
    pub action: NormStats,
    /// Of `s(t+1) - s(t)`, angles wrapped to [-pi, pi] (a forward model's delta target).
    pub delta: NormStats,
}

/// Accumulates [`DatasetStats`] transition by transition.
#[derive(Debug)]
pub(crate) struct StatsAccumulator {
    kinds: Vec<FeatureKind>,
    state: RunningStats,
    action: RunningStats,
    delta: RunningStats,
    scratch: Vec<f64>,
}

impl StatsAccumulator {
    pub(crate) fn new(layout: &Layout) -> Self {
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        StatsAccumulator {
            kinds: layout.state_kinds(),
            state: RunningStats::new(sd),
            action: RunningStats::new(ad),
            delta: RunningStats::new(sd),
            scratch: vec![0.0; sd],
        }
    }

    pub(crate) fn push(&mut self, s: &[f64], a: &[f64], next: &[f64]) {
        self.state.push(s);
        self.action.push(a);
        for (((d, k), x1), x0) in self.scratch.iter_mut().zip(&self.kinds).zip(next).zip(s) {
            *d = feature_error(*k, *x1, *x0);
        }
        self.delta.push(&self.scratch);
    }

    pub(crate) fn finish(&self, layout: &Layout, std_floor: f64) -> DatasetStats {
        let names = |v: Vec<&str>| v.into_iter().map(str::to_owned).collect::<Vec<_>>();
        DatasetStats {
            state: self.state.finish(names(layout.state_columns()), std_floor),
            action: self.action.finish(names(layout.action_columns()), std_floor),
            delta: self.delta.finish(names(layout.state_columns()), std_floor),
        }
    }
}
