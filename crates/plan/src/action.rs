//! Action models: `(s(t), s(t+1)) -> a(t)`, the inverse model's job in Eq. 4.9.

use crate::error::{PlanError, Result};
use crate::states::{check_finite, summarise};
use causarm_dataset::Matrix;
use causarm_layout::Layout;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::{ImKind, InverseModel};
use std::ops::Range;

/// Anything that gives the action `a(t)` that takes `s(t)` to `s(t+1)`: an inverse model, or the
/// [`OracleActions`] that read it off two states.
///
/// Rows are batched (row-major, `n x state_dim` in, `n x action_dim` out, in the layout's
/// action order: `a_0..a_6`, then `a_mgt`), so an open-loop plan costs one model call.
pub trait ActionModel {
    /// The layout of the states it reads and the actions it gives.
    fn layout(&self) -> &Layout;

    /// `a(t)` for each row of `states` (s(t)) and `next_states` (s(t+1)).
    fn actions(&self, states: &[f64], next_states: &[f64]) -> Result<Vec<f64>>;
}

/// Checks that `states` and `next_states` are the same whole number of states of `layout`;
/// returns the row count.
fn check_pairs(layout: &Layout, states: &[f64], next_states: &[f64]) -> Result<usize> {
    let width = layout.state_dim();
    for (what, v) in [("states", states), ("next states", next_states)] {
        if !v.len().is_multiple_of(width) {
            return Err(PlanError::Ragged { what: what.into(), values: v.len(), width });
        }
        check_finite(layout, what, v)?;
    }
    if states.len() != next_states.len() {
        return Err(PlanError::Length {
            what: "next states".into(),
            got: next_states.len() / width,
            reason: format!("one per state, and there are {}", states.len() / width),
        });
    }
    Ok(states.len() / width)
}

/// The exact action between two recorded states: the joint change `theta(t+1) - theta(t)` (what
/// the data records as `a_0..a_6`, bit for bit) and the magnet switch read off the magnet flags,
/// `a_mgt = mgt(t+1) - mgt(t)` (+1 switched on, -1 switched off, 0 kept). On a scripted episode's
/// own states it gives the recorded actions: the test oracle of the executor.
#[derive(Debug, Clone)]
pub struct OracleActions {
    layout: Layout,
    joints: Range<usize>,
    action_joints: Range<usize>,
    /// (state column, action column) of the magnet, if the layout has one.
    magnet: Option<(usize, usize)>,
}

impl OracleActions {
    /// The oracle of `layout`, which needs a `joints` state group of the size of its `joints`
    /// action group (a `magnet` group in both, if any).
    pub fn new(layout: Layout) -> Result<Self> {
        let joints = layout.require_state(JOINTS)?.1;
        let action_joints = layout.require_action(JOINTS)?.1;
        if joints.len() != action_joints.len() {
            return Err(PlanError::Config {
                field: "layout",
                reason: format!("{} joints in the state, {} in the action", joints.len(), action_joints.len()),
            });
        }
        let magnet = match (layout.state_range(MAGNET), layout.action_range(MAGNET)) {
            (Some(s), Some(a)) => Some((s.start, a.start)),
            (None, None) => None,
            _ => {
                return Err(PlanError::Config {
                    field: "layout",
                    reason: "a `magnet` group in only one of the state and the action".into(),
                });
            }
        };
        Ok(OracleActions { layout, joints, action_joints, magnet })
    }
}

impl ActionModel for OracleActions {
    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn actions(&self, states: &[f64], next_states: &[f64]) -> Result<Vec<f64>> {
        let n = check_pairs(&self.layout, states, next_states)?;
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        let mut out = vec![0.0; n * ad];
        for r in 0..n {
            let (s, next, a) = (&states[r * sd..][..sd], &next_states[r * sd..][..sd], &mut out[r * ad..][..ad]);
            for (k, c) in self.joints.clone().enumerate() {
                a[self.action_joints.start + k] = next[c] - s[c];
            }
            if let Some((sc, ac)) = self.magnet {
                a[ac] = (next[sc].round() - s[sc].round()).clamp(-1.0, 1.0);
            }
        }
        Ok(out)
    }
}

/// A trained inverse model as the action model of Eq. 4.9. A monolithic IM reads
/// `[s(t), s'(t+1)]` (the planned next state without its joints); a base IM also reads the
/// planned `theta(t+1)`. A pre-network predicts `theta(t+1)`, not actions: refused.
impl ActionModel for InverseModel {
    fn layout(&self) -> &Layout {
        InverseModel::layout(self)
    }

    fn actions(&self, states: &[f64], next_states: &[f64]) -> Result<Vec<f64>> {
        if self.kind() == ImKind::PreNetwork {
            return Err(PlanError::ImKind("pre-network"));
        }
        let layout = InverseModel::layout(self);
        let n = check_pairs(layout, states, next_states)?;
        let sd = layout.state_dim();
        // The models run in f32 (the dataset views' precision).
        // The sizes were checked, so building the matrices cannot fail.
        let to32 = |v: &[f64]| {
            Matrix::new(n, sd, v.iter().map(|&x| x as f32).collect())
                .map_err(|e| PlanError::Config { field: "states", reason: e.to_string() })
        };
        let (s, next) = (to32(states)?, to32(next_states)?);
        let out = self.predict(&s, &next)?;
        let actions: Vec<f64> = out.as_slice().iter().map(|&x| f64::from(x)).collect();
        if let Some(i) = actions.iter().position(|v| !v.is_finite()) {
            let ad = layout.action_dim().max(1);
            return Err(PlanError::NonFinite {
                what: "inverse model output".into(),
                row: i / ad,
                column: layout.action_columns().get(i % ad).map_or("?", |c| c).to_owned(),
                value: actions[i],
            });
        }
        Ok(actions)
    }
}

/// The action model's layout must be `expected` (the executor's or the planner's).
pub(crate) fn check_same_layout(expected: &Layout, model: &dyn ActionModel) -> Result<()> {
    if model.layout() != expected {
        return Err(PlanError::LayoutMismatch { expected: summarise(expected), found: summarise(model.layout()) });
    }
    Ok(())
}
