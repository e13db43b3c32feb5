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

/// Beyond the floor, for data from velocity-capped servos: an estimator that knows the cap.
///
/// With the servos at their cap, nearly every joint step is +-cap, so a(t) is one of 2^7 sign
/// patterns. This estimator weighs each pattern by how well it explains ef(t+1) (exact forward
/// kinematics of `theta(t) + a`, clipped to the joint limits, against the recorded ef(t+1), with
/// a Gaussian error of [`DECODING_SIGMA_M`]) and by the babbling's own prior on each joint's
/// direction (a uniform target over `[lo, hi]` lies above `theta` with probability
/// `(hi - theta) / (hi - lo)`), and gives each joint its more probable step. Its MAE on the data is
/// an error that some inverse model *can* reach, where the linear-Gaussian [`ImFloor`] (which
/// takes a(t) for Gaussian) is no bound.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SignDecoding {
    /// Transitions it was computed on (every `stride`-th).
    pub samples: usize,
    /// The cap x step duration it decoded with (rad).
    pub cap_rad: f64,
    /// MAE of the decoded a(t) (rad), averaged over the eight action columns as the IM's is.
    pub mae_rad: f64,
    /// The share of joint steps whose sign it got right (arm joints).
    pub signs_right: f64,
}

/// The effector error the sign decoding allows (m): the recorded ef(t+1) is f32, and a step that
/// falls short of the cap (a joint at its limit or near its target) moves the effector less.
pub const DECODING_SIGMA_M: f64 = 2e-3;

/// Computes [`SignDecoding`] on up to `max_samples` evenly spaced transitions of experiment-1 data
/// from babbling with uniform targets over `[lo, hi]` (per arm joint) and servos that move a joint
/// by at most `cap_rad` per step.
pub fn sign_decoding(
    data: &Transitions,
    cap_rad: f64,
    bounds: &[[f64; 2]],
    max_samples: usize,
) -> Result<SignDecoding> {
    const ARM: usize = 7;
    let (_, joints) = data.layout.require_state(groups::JOINTS).context("the sign decoding")?;
    let (_, ef) = data.layout.require_state(groups::EFFECTOR_POSITION).context("the sign decoding")?;
    anyhow::ensure!(joints == (0..8) && bounds.len() >= ARM, "the sign decoding needs experiment 1's layout");
    anyhow::ensure!(!data.is_empty(), "no transitions for the sign decoding");
    let scene = causarm_sim::Scene::new(causarm_sim::SceneConfig::panda())?;
    let limits = scene.joint_limits();
    let chain = scene.chain();
    let stride = data.len().div_ceil(max_samples).max(1);
    let rows: Vec<usize> = (0..data.len()).step_by(stride).collect();
    let (mut abs_error, mut right) = (0.0, 0usize);
    let mut q = vec![0.0; 8];
    for &r in &rows {
        let theta: Vec<f64> = data.states.row(r)[..8].iter().map(|&v| f64::from(v)).collect();
        let ef1: Vec<f64> = data.next_states.row(r)[ef.clone()].iter().map(|&v| f64::from(v)).collect();
        let a: Vec<f64> = data.actions.row(r)[..ARM].iter().map(|&v| f64::from(v)).collect();
        // Per joint: the log prior of stepping up and down, and the step each sign gives.
        let prior: Vec<[f64; 2]> = (0..ARM)
            .map(|j| {
                let [lo, hi] = bounds[j];
                let up = ((hi - theta[j]) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6);
                [up.ln(), (1.0 - up).ln()]
            })
            .collect();
        let step = |j: usize, down: bool| {
            let to = theta[j] + if down { -cap_rad } else { cap_rad };
            to.clamp(limits[j][0], limits[j][1]) - theta[j]
        };
        // log posterior of each pattern (bit j set: joint j steps down), then each joint's
        // probability of stepping down.
        let mut logp = [0.0f64; 1 << ARM];
        for (pattern, lp) in logp.iter_mut().enumerate() {
            q.copy_from_slice(&theta);
            let mut prior_sum = 0.0;
            for j in 0..ARM {
                let down = pattern >> j & 1 == 1;
                q[j] += step(j, down);
                prior_sum += prior[j][usize::from(down)];
            }
            let p = chain.position(&q);
            let miss = (0..3).map(|i| (p[i] - ef1[i]).powi(2)).sum::<f64>();
            *lp = prior_sum - miss / (2.0 * DECODING_SIGMA_M * DECODING_SIGMA_M);
        }
        let top = logp.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let weights: Vec<f64> = logp.iter().map(|l| (l - top).exp()).collect();
        let total: f64 = weights.iter().sum();
        for (j, &aj) in a.iter().enumerate() {
            let down: f64 = weights.iter().enumerate().filter(|(p, _)| p >> j & 1 == 1).map(|(_, w)| w).sum();
            let guess_down = down > 0.5 * total;
            abs_error += (step(j, guess_down) - aj).abs();
            right += usize::from(guess_down == (aj < 0.0));
        }
    }
    let n = rows.len() as f64;
    Ok(SignDecoding {
        samples: rows.len(),
        cap_rad,
        mae_rad: abs_error / (8.0 * n),
        signs_right: right as f64 / (ARM as f64 * n),
    })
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
    fn capped_babbling_is_decoded_far_below_its_gaussian_floor() {
        use causarm_datagen::{MotorBabbling, Routine, run_episode};
        let routine = MotorBabbling { steps_per_episode: 400, ..MotorBabbling::thesis_code(causarm_sim::Robot::Panda) };
        let mut scene = causarm_sim::Scene::new(routine.scene_config()).unwrap();
        let ep = run_episode(&routine, &mut scene, 0, 1).unwrap().episode;
        let n = 400;
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        let data = Transitions {
            layout: routine.layout(),
            states: Matrix::new(n, 11, f32s(&ep.states[..n * 11])).unwrap(),
            next_states: Matrix::new(n, 11, f32s(&ep.states[11..])).unwrap(),
            actions: Matrix::new(n, 8, f32s(&ep.actions)).unwrap(),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
        };
        let cap = 2.0 * routine.scene.step_duration_s();
        let bounds: Vec<[f64; 2]> = routine.min_rad.iter().zip(&routine.max_rad).map(|(&a, &b)| [a, b]).collect();
        let decoded = sign_decoding(&data, cap, &bounds, n).unwrap();
        let floor = im_floor(&data, n).unwrap();
        assert_eq!(decoded.samples, n);
        assert!(decoded.signs_right > 0.8, "{decoded:?}");
        assert!(decoded.mae_rad < 0.5 * floor.given_state_and_effector, "{decoded:?} vs {floor:?}");
        // Told the wrong cap, it decodes steps of the wrong size: the error grows.
        let wrong = sign_decoding(&data, 2.0 * cap, &bounds, n).unwrap();
        assert!(wrong.mae_rad > decoded.mae_rad + 0.5 * cap * 7.0 / 8.0 * 0.5, "{wrong:?} vs {decoded:?}");
    }

    #[test]
    fn the_floor_wants_experiment_1_data() {
        let mut data = transitions(100, |_, _| [0.0; 7]);
        data.layout = causarm_layout::Layout::experiment_2();
        assert!(im_floor(&data, 100).is_err());
    }
}
