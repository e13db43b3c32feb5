//! Beyond the thesis: how well any monolithic inverse model can do on experiment 1's data.

use anyhow::{Context, Result};
use causarm_dataset::Transitions;
use causarm_layout::groups;
use serde::{Deserialize, Serialize};

/// Beyond the thesis: how well *any* monolithic inverse model can do on these data, to first order.
///
/// The monolithic IM sees `[s(t), ef(t+1)]` but must output all eight joint changes. Linearised at
/// `theta(t)`, the effector change is `J a` (J: 3 x 7), so `ef(t+1)` pins down three directions of
/// the action and leaves four free. With the action modelled as Gaussian given `theta(t)` (a linear
/// regression on `theta(t)`, residual covariance `S`), the best estimate from `ef(t+1)` has the
/// posterior covariance `S - S J^T (J S J^T)^-1 J S`, and its MAE per joint is `sqrt(2/pi)` times the
/// posterior standard deviation. `given_state` is the same without `ef(t+1)`: the regression's own
/// error. Both are averaged over the eight action columns (the gripper's is 0), as the IM's MAE is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImFloor {
    /// Transitions it was computed on (every `stride`-th).
    pub samples: usize,
    /// Expected MAE (rad) of the best linear-Gaussian estimate of a(t) from theta(t) alone.
    pub given_state: f64,
    /// Expected MAE (rad) of the best linear-Gaussian estimate from theta(t) and ef(t+1).
    pub given_state_and_effector: f64,
}

/// Computes [`ImFloor`] on up to `max_samples` evenly spaced transitions of experiment-1 data.
pub fn im_floor(data: &Transitions, max_samples: usize) -> Result<ImFloor> {
    use faer::Mat;
    use faer::linalg::solvers::Solve;
    const ARM: usize = 7;
    let (_, joints) = data.layout.require_state(groups::JOINTS).context("the inverse-model floor")?;
    anyhow::ensure!(
        joints == (0..8) && data.layout.action_dim() == 8 && data.layout.state_dim() == 11,
        "the inverse-model floor needs experiment 1's layout (joints first, 11 state and 8 action columns)"
    );
    anyhow::ensure!(data.len() > 4 * (ARM + 1), "too few transitions for the inverse-model floor");
    let stride = data.len().div_ceil(max_samples).max(1);
    let rows: Vec<usize> = (0..data.len()).step_by(stride).collect();
    let theta = |r: usize, j: usize| f64::from(data.states.row(r)[j]);
    let action = |r: usize, j: usize| f64::from(data.actions.row(r)[j]);

    // a(t) ~ theta(t) regression: X = [theta(t), 1], normal equations by Cholesky.
    let x = Mat::<f64>::from_fn(rows.len(), ARM + 1, |i, j| if j < ARM { theta(rows[i], j) } else { 1.0 });
    let y = Mat::<f64>::from_fn(rows.len(), ARM, |i, j| action(rows[i], j));
    let xtx = x.transpose() * &x;
    let coef = xtx
        .llt(faer::Side::Lower)
        .map_err(|_| anyhow::anyhow!("the joint configurations are degenerate (X^T X is singular)"))?
        .solve(x.transpose() * &y);
    let residual = &y - &x * &coef;
    let cov = residual.transpose() * &residual * faer::Scale(1.0 / rows.len() as f64);
    let gauss_mae = |var: f64| (2.0 / std::f64::consts::PI).sqrt() * var.max(0.0).sqrt();
    let given_state = (0..ARM).map(|j| gauss_mae(cov[(j, j)])).sum::<f64>() / 8.0;

    let mut scene = causarm_sim::Scene::new(causarm_sim::SceneConfig::panda())?;
    let mut total = 0.0;
    for &r in &rows {
        let q: Vec<f64> = (0..scene.joints().len()).map(|j| theta(r, j)).collect();
        let (jp, _) = scene.effector_jacobian(&q);
        let n = q.len();
        let jac = Mat::<f64>::from_fn(3, ARM, |i, j| jp[i * n + j]);
        let sj = &cov * jac.transpose(); // 7 x 3
        let mut jsj = &jac * &sj; // 3 x 3
        for i in 0..3 {
            jsj[(i, i)] += 1e-12;
        }
        let gain = jsj.llt(faer::Side::Lower).map_err(|_| anyhow::anyhow!("singular J S J^T"))?.solve(sj.transpose());
        let posterior = &cov - &sj * &gain;
        total += (0..ARM).map(|j| gauss_mae(posterior[(j, j)])).sum::<f64>() / 8.0;
    }
    Ok(ImFloor { samples: rows.len(), given_state, given_state_and_effector: total / rows.len() as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use causarm_dataset::Matrix;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// Experiment-1 transitions at random arm configurations with actions from `action(theta, rng)`.
    fn transitions(n: usize, action: impl Fn(&[f32], &mut rand_chacha::ChaCha8Rng) -> [f32; 7]) -> Transitions {
        let layout = causarm_layout::Layout::experiment_1();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut states, mut actions) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let theta: Vec<f32> = (0..7).map(|_| rng.random_range(-1.5..1.5f32)).collect();
            let a = action(&theta, &mut rng);
            states.extend(theta.iter().copied().chain([0.0; 4]));
            actions.extend(a.iter().copied().chain([0.0]));
        }
        let states = Matrix::new(n, 11, states).unwrap();
        Transitions {
            layout,
            next_states: states.clone(),
            states,
            actions: Matrix::new(n, 8, actions).unwrap(),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
        }
    }

    #[test]
    fn actions_that_follow_from_the_state_leave_no_floor() {
        let data = transitions(600, |theta, _| std::array::from_fn(|j| 0.1 * theta[j] - 0.02));
        let floor = im_floor(&data, 200).unwrap();
        assert_eq!(floor.samples, 200);
        assert!(floor.given_state < 1e-5 && floor.given_state_and_effector < 1e-5, "{floor:?}");
    }

    #[test]
    fn random_actions_leave_the_gaussian_mae_and_seeing_the_effector_removes_three_of_seven_directions() {
        let sigma = 0.05;
        let normal = Normal::new(0.0, sigma).unwrap();
        let data = transitions(4000, |_, rng| std::array::from_fn(|_| normal.sample(rng) as f32));
        let floor = im_floor(&data, 4000).unwrap();
        // 7 of the 8 columns vary, each with MAE sqrt(2/pi) sigma.
        let expected = (2.0 / std::f64::consts::PI).sqrt() * sigma * 7.0 / 8.0;
        assert!((floor.given_state / expected - 1.0).abs() < 0.03, "{} vs {expected}", floor.given_state);
        // The posterior variances sum to 4/7 of the prior's; their square roots average below 1.
        let ratio = floor.given_state_and_effector / floor.given_state;
        // Leverages h_ii sum to 3, so the mean of sqrt(1 - h_ii) lies in [4/7, sqrt(4/7)].
        assert!((0.55..0.78).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn the_floor_wants_experiment_1_data() {
        let mut data = transitions(100, |_, _| [0.0; 7]);
        data.layout = causarm_layout::Layout::experiment_2();
        assert!(im_floor(&data, 100).is_err());
    }
}
