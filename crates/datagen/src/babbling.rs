//! Motor babbling (experiment 1): a random target configuration every step.

use crate::validate::Fields;
use crate::{Action, DatagenError, EpisodeStats, Policy, Routine};
use causarm_layout::Layout;
use causarm_sim::{Observation, Robot, Scene, SceneConfig};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Table 5.1 of the thesis: the Panda's babbling range (rad), the gripper (theta_7) fixed.
// The table's -3.142 is a printed bound, not pi.
#[allow(clippy::approx_constant)]
pub const TABLE_5_1_MIN_RAD: [f64; 8] = [-2.967, -1.833, -2.967, -3.142, -2.967, -0.087, -2.967, 0.0];
/// Table 5.1 upper bounds.
pub const TABLE_5_1_MAX_RAD: [f64; 8] = [2.967, 1.833, 2.967, 0.0, 2.967, 3.822, 2.967, 0.0];

/// The widest babbling bound accepted (rad): a full turn either way.
const MAX_TARGET_RAD: f64 = std::f64::consts::TAU;

/// The largest `sigma_fraction` accepted: 100 half-ranges is a uniform draw at the bounds already.
const MAX_SIGMA_FRACTION: f64 = 100.0;

/// Motor babbling of the Panda. Each step draws a target for each arm joint from a normal
/// distribution centred on the middle of Table 5.1's range, with a standard deviation of
/// `sigma_fraction` x half the range, clipped to Table 5.1's range; the scene then clips to the
/// official joint limits (Table 5.1 is ~0.07 rad wider at each end). The gripper stays open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorBabbling {
    /// Steps per episode (the thesis ran one long run; episodes of this length are its blocks).
    pub steps_per_episode: usize,
    /// Lower bound of each target (rad; the last entry is the gripper).
    pub min_rad: Vec<f64>,
    /// Upper bound of each target.
    pub max_rad: Vec<f64>,
    /// Standard deviation as a fraction of half the range.
    pub sigma_fraction: f64,
    /// The gripper opening held throughout (m): open.
    pub gripper_m: f64,
    /// The scene.
    pub scene: SceneConfig,
}

impl Default for MotorBabbling {
    fn default() -> Self {
        MotorBabbling {
            steps_per_episode: 1000,
            min_rad: TABLE_5_1_MIN_RAD.to_vec(),
            max_rad: TABLE_5_1_MAX_RAD.to_vec(),
            sigma_fraction: 0.5,
            gripper_m: 0.04,
            scene: SceneConfig::panda(),
        }
    }
}

impl Routine for MotorBabbling {
    fn name(&self) -> &'static str {
        "motor_babbling"
    }
    fn experiment(&self) -> &'static str {
        "experiment_1"
    }
    fn scene_config(&self) -> SceneConfig {
        self.scene.clone()
    }
    fn layout(&self) -> Layout {
        Layout::experiment_1()
    }
    fn max_steps(&self) -> usize {
        self.steps_per_episode
    }
    fn config_json(&self) -> String {
        serde_json::to_string(self).expect("config serialises")
    }
    fn validate(&self) -> Result<(), DatagenError> {
        let f = Fields::new("motor_babbling");
        f.episode_steps("steps_per_episode", self.steps_per_episode)?;
        f.scene(&self.scene, Robot::Panda, None)?;
        let n = self.scene.robot.joint_count();
        for (field, bounds) in [("min_rad", &self.min_rad), ("max_rad", &self.max_rad)] {
            if bounds.len() != n {
                return Err(
                    f.error(field, format!("{} values for the {}'s {n} joints", bounds.len(), self.scene.robot))
                );
            }
            if let Some((j, v)) = bounds.iter().enumerate().find(|(_, v)| !(v.is_finite() && v.abs() <= MAX_TARGET_RAD))
            {
                return Err(
                    f.error(&format!("{field}[{j}]"), format!("{v} is not a finite angle within +-{MAX_TARGET_RAD}"))
                );
            }
        }
        if let Some(j) = (0..n).find(|&j| self.min_rad[j] > self.max_rad[j]) {
            let (lo, hi) = (self.min_rad[j], self.max_rad[j]);
            return Err(
                f.error(&format!("min_rad[{j}]"), format!("{lo} is above max_rad[{j}] = {hi}: the range is empty"))
            );
        }
        f.number("sigma_fraction", self.sigma_fraction, 0.0, false, MAX_SIGMA_FRACTION)?;
        f.length("gripper_m", self.gripper_m)
    }
    fn policy(&self, rng: ChaCha8Rng) -> Box<dyn Policy> {
        let dists = self
            .min_rad
            .iter()
            .zip(&self.max_rad)
            .take(7)
            .map(|(lo, hi)| {
                let sigma = (0.5 * (hi - lo) * self.sigma_fraction).max(1e-12);
                (Normal::new(0.5 * (lo + hi), sigma).expect("finite sigma"), *lo, *hi)
            })
            .collect();
        Box::new(Babbler { dists, gripper_m: self.gripper_m, rng })
    }
}

struct Babbler {
    dists: Vec<(Normal<f64>, f64, f64)>,
    gripper_m: f64,
    rng: ChaCha8Rng,
}

impl Policy for Babbler {
    fn act(&mut self, _scene: &mut Scene, _obs: &Observation) -> Option<Action> {
        let mut q: Vec<f64> = self.dists.iter().map(|(d, lo, hi)| d.sample(&mut self.rng).clamp(*lo, *hi)).collect();
        q.push(self.gripper_m);
        Some(Action::absolute(q))
    }
    fn stats(&self) -> EpisodeStats {
        EpisodeStats::default()
    }
}

/// Empty-handed babbling around the current pose, for the iiwa: each joint's target is the
/// current angle plus a uniform draw in [-spread, spread]; joint 7 (theta_6) is held at 0.
pub(crate) fn local_babble(rng: &mut ChaCha8Rng, joints: &[f64], spread_rad: f64) -> Vec<f64> {
    let mut q: Vec<f64> = joints.iter().map(|q| q + rng.random_range(-spread_rad..=spread_rad)).collect();
    q[6] = 0.0;
    q
}
