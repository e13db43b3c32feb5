//! Errors in physical units, per output group (a forward model's heads, an inverse model's
//! action groups).

use crate::error::{Result, no_such_group};
use causarm_layout::{Group, feature_error};
use serde::{Deserialize, Serialize};

/// The error of one output group over a set of transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupError {
    /// The group's name, e.g. `effector_position`.
    pub group: String,
    /// The group's unit, e.g. `m` or `rad`.
    pub unit: String,
    /// Mean absolute error over rows and columns (angles: of the wrapped difference), in `unit`.
    pub mae: f64,
    /// Root mean squared error, in `unit`.
    pub rmse: f64,
}

/// A model's errors on a set of transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// One entry per output group, in output order.
    pub groups: Vec<GroupError>,
    /// Eq. 4.2 on these data: the mean over groups of the MSE in normalised target units (the
    /// training loss's scale).
    pub loss: f64,
    /// Transitions evaluated.
    pub samples: usize,
}

impl Metrics {
    /// The entry of the group of that name (e.g. [`causarm_layout::groups::JOINTS`]), or
    /// [`crate::ModelError::NoSuchGroup`] naming it and the groups there are.
    pub fn group(&self, name: &str) -> Result<&GroupError> {
        self.groups
            .iter()
            .find(|g| g.group == name)
            .ok_or_else(|| no_such_group(name, "the metrics", self.groups.iter().map(|g| g.group.as_str())))
    }

    /// The MAE of the group of that name, or [`crate::ModelError::NoSuchGroup`].
    pub fn try_mae(&self, name: &str) -> Result<f64> {
        Ok(self.group(name)?.mae)
    }

    /// The MAE of the group of that name.
    ///
    /// # Panics
    /// If the metrics have no such group (a caller's bug: the groups are the model's outputs); the
    /// message names it. Use [`Metrics::try_mae`] where the group may be absent.
    pub fn mae(&self, name: &str) -> f64 {
        self.try_mae(name).unwrap_or_else(|e| panic!("{e}"))
    }
}

/// Per-group errors of `pred` against `target` (both `n x sum(group sizes)`, row-major); `std`
/// gives the normalisation of each column for the loss.
pub(crate) fn group_errors(groups: &[Group], pred: &[f32], target: &[f32], std: &[f64]) -> Metrics {
    let d: usize = groups.iter().map(Group::len).sum();
    let n = pred.len() / d.max(1);
    let mut out = Vec::with_capacity(groups.len());
    let mut loss = 0.0;
    let mut start = 0;
    for g in groups {
        let (mut abs, mut sq, mut nsq) = (0.0f64, 0.0f64, 0.0f64);
        for r in 0..n {
            for j in start..start + g.len() {
                let e = feature_error(g.kind, pred[r * d + j] as f64, target[r * d + j] as f64);
                abs += e.abs();
                sq += e * e;
                nsq += (e / std[j]).powi(2);
            }
        }
        let count = (n * g.len()).max(1) as f64;
        loss += nsq / count;
        out.push(GroupError {
            group: g.name.clone(),
            unit: g.unit.clone(),
            mae: abs / count,
            rmse: (sq / count).sqrt(),
        });
        start += g.len();
    }
    Metrics { loss: loss / groups.len().max(1) as f64, groups: out, samples: n }
}
