//! Errors in physical units, per output group (a forward model's heads, an inverse model's
//! action groups).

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
    /// The entry of the group of that name.
    pub fn group(&self, name: &str) -> Option<&GroupError> {
        self.groups.iter().find(|g| g.group == name)
    }

    /// The MAE of the group of that name (NaN if there is none).
    pub fn mae(&self, name: &str) -> f64 {
        self.group(name).map_or(f64::NAN, |g| g.mae)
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
