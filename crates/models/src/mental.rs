//! Mental simulation (Section 4.4, Eq. 4.5): the forward model chained on its own predictions,
//! `s^(t) = FM[s^(t-1), a(t-1)]`, from a true `s(0)` through recorded actions; its error `E(k)` per
//! head, `k` steps ahead (Eq. 5.2).

use crate::error::{ModelError, Result, no_such_group};
use crate::fm::ForwardModel;
use crate::model::check_matrix;
use causarm_dataset::Trajectory;
use causarm_layout::feature_error;
use causarm_layout::stats::mean_std;
use serde::{Deserialize, Serialize};

/// `E(k)` of one head for `k = 1..=horizon`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MentalSimHead {
    /// The state group.
    pub group: String,
    /// Its unit.
    pub unit: String,
    /// `E(k)`: the mean over windows of the head's MAE `k` steps ahead (index `k - 1`).
    pub mean: Vec<f64>,
    /// The standard deviation over windows of that MAE.
    pub std: Vec<f64>,
}

/// The outcome of a mental simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MentalSimReport {
    /// Steps simulated.
    pub horizon: usize,
    /// Windows (the thesis's `N` trajectories).
    pub windows: usize,
    /// One entry per state group.
    pub heads: Vec<MentalSimHead>,
}

impl MentalSimReport {
    /// The entry of the group of that name, or [`ModelError::NoSuchGroup`] naming it.
    pub fn head(&self, name: &str) -> Result<&MentalSimHead> {
        self.heads
            .iter()
            .find(|h| h.group == name)
            .ok_or_else(|| no_such_group(name, "the mental simulation", self.heads.iter().map(|h| h.group.as_str())))
    }
}

/// Chains `fm` over windows of `horizon` steps cut from `trajectories` (held-out episodes: states
/// `s(0..=T)` and actions `a(0..T)`), one window starting every `stride` steps of each trajectory
/// (`stride = horizon` cuts disjoint windows, like the thesis's 10-step trajectories). All windows
/// step together as one batch.
pub fn mental_simulation(
    fm: &ForwardModel,
    trajectories: &[Trajectory],
    horizon: usize,
    stride: usize,
) -> Result<MentalSimReport> {
    if horizon == 0 || stride == 0 {
        return Err(crate::error::invalid("mental simulation", "horizon and stride must be at least 1"));
    }
    let layout = fm.layout();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    // (trajectory, start step) of every window.
    let mut windows = Vec::new();
    for (ti, t) in trajectories.iter().enumerate() {
        check_matrix("trajectory states", &t.states, sd)?;
        check_matrix("trajectory actions", &t.actions, ad)?;
        let steps = t.actions.rows().min(t.states.rows().saturating_sub(1));
        if steps >= horizon {
            windows.extend((0..=steps - horizon).step_by(stride).map(|s| (ti, s)));
        }
    }
    if windows.is_empty() {
        return Err(ModelError::Empty(format!("no trajectory has {horizon} steps")));
    }
    let w = windows.len();
    let mut state: Vec<f32> = windows.iter().flat_map(|&(ti, s)| trajectories[ti].states.row(s).to_vec()).collect();
    let groups: Vec<_> = layout.state_groups().map(|(g, r)| (g.clone(), r)).collect();
    let mut heads: Vec<MentalSimHead> = groups
        .iter()
        .map(|(g, _)| MentalSimHead { group: g.name.clone(), unit: g.unit.clone(), mean: vec![], std: vec![] })
        .collect();
    let mut actions = Vec::with_capacity(w * ad);
    for k in 1..=horizon {
        actions.clear();
        actions.extend(windows.iter().flat_map(|&(ti, s)| trajectories[ti].actions.row(s + k - 1).iter().copied()));
        state = fm.predict_rows(&state, &actions)?;
        for ((g, range), head) in groups.iter().zip(&mut heads) {
            let maes: Vec<f64> = windows
                .iter()
                .enumerate()
                .map(|(wi, &(ti, s))| {
                    let truth = trajectories[ti].states.row(s + k);
                    range
                        .clone()
                        .map(|c| feature_error(g.kind, state[wi * sd + c] as f64, truth[c] as f64).abs())
                        .sum::<f64>()
                        / range.len() as f64
                })
                .collect();
            let (mean, std) = mean_std(&maes);
            head.mean.push(mean);
            head.std.push(std);
        }
    }
    tracing::info!(windows = w, horizon, "mental simulation done");
    Ok(MentalSimReport { horizon, windows: w, heads })
}
