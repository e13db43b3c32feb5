//! The padding tail (Eq. 4.10): on the edge-padded end of a plan an optimal model's actions are
//! ~0.

use crate::action::ActionModel;
use crate::error::{PlanError, Result};
use crate::planner::Plan;
use causarm_layout::groups::JOINTS;
use serde::{Deserialize, Serialize};

/// The action model's actions on the padded part of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaddingTail {
    /// Padded transitions measured: `t = T..L-1`, from `s^(t)` to `s^(t+1)`.
    pub steps: usize,
    /// `||a^(t)||_2` of the whole action vector (joint changes in rad and `a_mgt`), per padded
    /// transition.
    pub norms: Vec<f64>,
    /// `||a^(t)||_2` of the joint changes alone (rad).
    pub joint_norms: Vec<f64>,
    /// Mean of `norms` (`None` when the plan has no padding).
    pub mean_norm: Option<f64>,
    /// Largest of `norms`.
    pub max_norm: Option<f64>,
    /// Mean of `joint_norms`.
    pub mean_joint_norm: Option<f64>,
}

/// Measures Eq. 4.10 on `plan` (the planned states `s^(1..L)`) of an episode whose true length
/// is `true_steps` = T transitions: the actions `a^(t) = model[s^(t), s^(t+1)]` for `t >= T`,
/// where the plan is padding (an edge-padded plan repeats `s(T)` there). `true_steps` must be in
/// `1..=L`; `true_steps = L` means no padding (empty figures).
pub fn padding_tail(model: &dyn ActionModel, plan: &Plan, true_steps: usize) -> Result<PaddingTail> {
    let layout = model.layout();
    let sd = layout.state_dim();
    if plan.width() != sd {
        return Err(PlanError::Width {
            what: "plan".into(),
            expected: sd,
            got: plan.width(),
            layout: crate::states::summarise(layout),
        });
    }
    let len = plan.len();
    if true_steps == 0 || true_steps > len {
        return Err(PlanError::Length {
            what: "true episode".into(),
            got: true_steps,
            reason: format!("it must be in 1..={len}, the plan's length"),
        });
    }
    let steps = len - true_steps;
    // Transition t goes from s^(t) (plan row t - 1; t >= 1 here) to s^(t + 1) (row t).
    let from = &plan.states()[(true_steps - 1) * sd..(len - 1) * sd];
    let to = &plan.states()[true_steps * sd..];
    let actions = if steps > 0 { model.actions(from, to)? } else { Vec::new() };
    let joints = layout.require_action(JOINTS)?.1;
    let ad = layout.action_dim();
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let norms: Vec<f64> = actions.chunks_exact(ad).map(norm).collect();
    let joint_norms: Vec<f64> = actions.chunks_exact(ad).map(|a| norm(&a[joints.clone()])).collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    Ok(PaddingTail {
        steps,
        mean_norm: mean(&norms),
        max_norm: norms.iter().copied().reduce(f64::max),
        mean_joint_norm: mean(&joint_norms),
        norms,
        joint_norms,
    })
}
