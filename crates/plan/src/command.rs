//! A learned servo-command model: the command that achieves a wanted joint change, from what
//! the robot observes, with no look-ahead in the simulator.
//!
//! The arm's position servos lag: in one environment step a joint covers only part of the way
//! to its target, and how far depends on its velocity. The state holds no velocities, but the
//! executor knows what the last step achieved and what it commanded, and for a servo that is
//! linear between saturations those two fix the velocity now. So the command offset
//! `e(t) = target(t) - theta(t)` is modelled as linear in
//! `x(t) = [a(t), a(t-1), e(t-1), 1]` (the wanted change, the last achieved change, the last
//! command offset), jointly over all joints so that the links' inertial coupling is in it:
//! `e(t) = W^T x(t)`, fitted by ridge-regularised least squares on recorded episodes'
//! `a_*` and `cmd_*` columns ([`CommandModel::fit`]).

use crate::error::{PlanError, Result};
use causarm_layout::Layout;
use causarm_layout::groups::JOINTS;
use serde::{Deserialize, Serialize};

/// Ridge term added to the normal equations' diagonal (relative to their mean diagonal): keeps
/// the fit defined when a joint never moves in the data.
const RIDGE: f64 = 1e-9;

/// One recorded episode's columns, as the dataset stores them: `T + 1` states, `T` actions and
/// `T` commands (the commanded change `target - theta(t)`), row-major in the layout's order.
#[derive(Debug, Clone, Copy)]
pub struct CommandEpisode<'a> {
    /// `(T + 1) x state_dim`.
    pub states: &'a [f64],
    /// `T x action_dim`.
    pub actions: &'a [f64],
    /// `T x command_dim`.
    pub commands: &'a [f64],
}

/// How well a fitted [`CommandModel`] reproduces recorded commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandFit {
    /// Steps fitted on.
    pub steps: usize,
    /// Mean absolute error of the predicted command offset, over joints and steps (rad).
    pub mae_rad: f64,
    /// The same for the baseline `e(t) = a(t)` (servo targets at `theta(t) + a`), for scale.
    pub delta_mae_rad: f64,
}

/// The learned map `[a(t), a(t-1), e(t-1)] -> e(t)` (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandModel {
    /// Arm joints `n`.
    joints: usize,
    /// `(3n + 1) x n`, row-major: column `j` gives joint `j`'s offset.
    weights: Vec<f64>,
    /// The fit on its own training steps.
    fit: CommandFit,
}

/// What the executor carries from one step to the next for a [`CommandModel`].
#[derive(Debug, Clone, PartialEq)]
pub struct CommandHistory {
    /// `a(t-1)`: the joint change the last step achieved (zeros before the first step: the arm
    /// starts at rest).
    pub achieved: Vec<f64>,
    /// `e(t-1)`: the last command offset sent (zeros before the first step).
    pub commanded: Vec<f64>,
}

impl CommandHistory {
    /// The history of an arm of `joints` joints at rest.
    pub fn at_rest(joints: usize) -> Self {
        CommandHistory { achieved: vec![0.0; joints], commanded: vec![0.0; joints] }
    }
}

impl CommandModel {
    /// Fits the model on `episodes` of `layout` (which needs a `joints` action group and a
    /// command group of the same size). An episode whose columns do not match the layout, or
    /// data with fewer steps than features, is an error.
    pub fn fit<'a>(layout: &Layout, episodes: impl IntoIterator<Item = CommandEpisode<'a>>) -> Result<Self> {
        let joints = layout.require_action(JOINTS)?.1;
        let n = joints.len();
        let (sd, ad, cd) = (layout.state_dim(), layout.action_dim(), layout.command_dim());
        if cd != n {
            return Err(PlanError::Config {
                field: "layout",
                reason: format!("{cd} command columns for {n} joint actions; the command model needs one per joint"),
            });
        }
        let f = 3 * n + 1;
        let mut xtx = vec![0.0; f * f];
        let mut xty = vec![0.0; f * n];
        let mut rows: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        for (k, ep) in episodes.into_iter().enumerate() {
            let steps = ep.actions.len() / ad.max(1);
            if ep.actions.len() != steps * ad || ep.commands.len() != steps * cd || ep.states.len() != (steps + 1) * sd
            {
                return Err(PlanError::Config {
                    field: "episodes",
                    reason: format!(
                        "episode {k}: {} state, {} action and {} command values do not make T + 1 states, T actions \
                         and T commands of the layout",
                        ep.states.len(),
                        ep.actions.len(),
                        ep.commands.len()
                    ),
                });
            }
            let mut history = CommandHistory::at_rest(n);
            for t in 0..steps {
                let wanted = &ep.actions[t * ad..(t + 1) * ad][joints.clone()];
                let e = &ep.commands[t * cd..(t + 1) * cd];
                if wanted.iter().chain(e).any(|v| !v.is_finite()) {
                    return Err(PlanError::Config {
                        field: "episodes",
                        reason: format!("episode {k}, step {t}: a non-finite action or command"),
                    });
                }
                let x = features(wanted, &history);
                for i in 0..f {
                    for j in 0..f {
                        xtx[i * f + j] += x[i] * x[j];
                    }
                    for j in 0..n {
                        xty[i * n + j] += x[i] * e[j];
                    }
                }
                rows.push((x, e.to_vec()));
                history = CommandHistory { achieved: wanted.to_vec(), commanded: e.to_vec() };
            }
        }
        if rows.len() < f {
            return Err(PlanError::Config {
                field: "episodes",
                reason: format!("{} recorded steps; the command model needs at least {f}", rows.len()),
            });
        }
        let weights = solve_normal(&xtx, &xty, f, n)?;
        let mut model =
            CommandModel { joints: n, weights, fit: CommandFit { steps: 0, mae_rad: 0.0, delta_mae_rad: 0.0 } };
        let (mut err, mut delta) = (0.0, 0.0);
        for (x, e) in &rows {
            let p = model.apply(x);
            err += p.iter().zip(e).map(|(p, e)| (p - e).abs()).sum::<f64>();
            delta += x[..n].iter().zip(e).map(|(a, e)| (a - e).abs()).sum::<f64>();
        }
        let m = (rows.len() * n) as f64;
        model.fit = CommandFit { steps: rows.len(), mae_rad: err / m, delta_mae_rad: delta / m };
        Ok(model)
    }

    /// Arm joints.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// The fit on its own training steps.
    pub fn fit_report(&self) -> CommandFit {
        self.fit
    }

    /// The command offset `e(t)` (servo targets `theta(t) + e(t)`) for the wanted change `a(t)`
    /// after `history`.
    pub fn command(&self, wanted: &[f64], history: &CommandHistory) -> Vec<f64> {
        self.apply(&features(wanted, history))
    }

    fn apply(&self, x: &[f64]) -> Vec<f64> {
        let n = self.joints;
        (0..n).map(|j| x.iter().enumerate().map(|(i, xi)| xi * self.weights[i * n + j]).sum()).collect()
    }
}

fn features(wanted: &[f64], history: &CommandHistory) -> Vec<f64> {
    let mut x = Vec::with_capacity(3 * wanted.len() + 1);
    x.extend_from_slice(wanted);
    x.extend_from_slice(&history.achieved);
    x.extend_from_slice(&history.commanded);
    x.push(1.0);
    x
}

/// `W` of `(X^T X + ridge) W = X^T Y` by Cholesky (faer).
fn solve_normal(xtx: &[f64], xty: &[f64], f: usize, n: usize) -> Result<Vec<f64>> {
    use faer::Mat;
    use faer::linalg::solvers::Solve;
    let scale = (0..f).map(|i| xtx[i * f + i]).sum::<f64>() / f as f64;
    let a = Mat::<f64>::from_fn(f, f, |i, j| xtx[i * f + j] + if i == j { RIDGE * scale.max(1e-300) } else { 0.0 });
    let b = Mat::<f64>::from_fn(f, n, |i, j| xty[i * n + j]);
    let w = a
        .llt(faer::Side::Lower)
        .map_err(|_| PlanError::Config {
            field: "episodes",
            reason: "the recorded actions and commands are degenerate (X^T X is not positive definite)".into(),
        })?
        .solve(&b);
    let out: Vec<f64> = (0..f).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| w[(i, j)]).collect();
    if out.iter().any(|v| !v.is_finite()) {
        return Err(PlanError::Config { field: "episodes", reason: "the command model's fit is not finite".into() });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Commands from a known linear law are recovered exactly.
    #[test]
    fn a_linear_servo_law_is_recovered() {
        let layout = Layout::experiment_3();
        let (sd, ad, n) = (layout.state_dim(), layout.action_dim(), 7);
        let mut rng = 12345u64;
        let mut next = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut eps = Vec::new();
        for _ in 0..5 {
            let steps = 30;
            let states = vec![0.0; (steps + 1) * sd];
            let mut actions = vec![0.0; steps * ad];
            let mut commands = vec![0.0; steps * n];
            let mut h = CommandHistory::at_rest(n);
            for t in 0..steps {
                for j in 0..n {
                    actions[t * ad + j] = 0.1 * next();
                }
                for j in 0..n {
                    let a = actions[t * ad + j];
                    commands[t * n + j] = 2.5 * a - 0.7 * h.achieved[j] + 0.2 * h.commanded[j] + 0.01 * j as f64;
                }
                h = CommandHistory {
                    achieved: actions[t * ad..t * ad + n].to_vec(),
                    commanded: commands[t * n..(t + 1) * n].to_vec(),
                };
            }
            eps.push((states, actions, commands));
        }
        let model = CommandModel::fit(
            &layout,
            eps.iter().map(|(s, a, c)| CommandEpisode { states: s, actions: a, commands: c }),
        )
        .unwrap();
        assert!(model.fit_report().mae_rad < 1e-6, "{:?}", model.fit_report());
        assert!(model.fit_report().delta_mae_rad > 1e-2);
        let h = CommandHistory { achieved: vec![0.05; n], commanded: vec![0.1; n] };
        let e = model.command(&[0.02; 7], &h);
        for (j, v) in e.iter().enumerate() {
            let want = 2.5 * 0.02 - 0.7 * 0.05 + 0.2 * 0.1 + 0.01 * j as f64;
            assert!((v - want).abs() < 1e-6, "joint {j}: {v} vs {want}");
        }
    }

    #[test]
    fn too_few_steps_or_ragged_episodes_are_refused() {
        let layout = Layout::experiment_3();
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        let s = vec![0.0; 2 * sd];
        let a = vec![0.0; ad];
        let c = vec![0.0; 7];
        let e = CommandModel::fit(&layout, [CommandEpisode { states: &s, actions: &a, commands: &c }]).unwrap_err();
        assert!(e.to_string().contains("at least"), "{e}");
        let e =
            CommandModel::fit(&layout, [CommandEpisode { states: &s[..sd], actions: &a, commands: &c }]).unwrap_err();
        assert!(e.to_string().contains("episode 0"), "{e}");
    }
}
