//! Motor babbling (experiment 1): a random target configuration every step.

use crate::validate::Fields;
use crate::{Action, DatagenError, EpisodeStats, Policy, Routine};
use causarm_layout::{FeatureKind, Group, Layout, groups};
use causarm_sim::{Observation, Robot, Scene, SceneConfig, ServoConfig};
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

/// The Panda's official joint limits (rad), the gripper's entry 0 as in Table 5.1: the range the
/// thesis's code drew its uniform targets from (a test checks them against the MJCF's).
pub const PANDA_MIN_RAD: [f64; 8] = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973, 0.0];
/// The Panda's official upper joint limits (rad).
pub const PANDA_MAX_RAD: [f64; 8] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973, 0.0];
/// The KUKA iiwa 14's joint limits (rad), lower; the upper are their negatives.
pub const IIWA14_MIN_RAD: [f64; 7] = [-2.96706, -2.0944, -2.96706, -2.0944, -2.96706, -2.0944, -3.05433];

/// How each step's joint targets are drawn.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetDistribution {
    /// The thesis's text: normal around the middle of `[min_rad, max_rad]` with a standard
    /// deviation of `sigma_fraction` x half the range, clipped to it.
    #[default]
    Normal,
    /// The thesis's code (myGym's `action_space.sample()`): uniform over `[min_rad, max_rad]`.
    Uniform,
}

impl TargetDistribution {
    fn is_normal(&self) -> bool {
        *self == TargetDistribution::Normal
    }
}

/// The widest babbling bound accepted (rad): a full turn either way.
const MAX_TARGET_RAD: f64 = std::f64::consts::TAU;

/// The largest `sigma_fraction` accepted: 100 half-ranges is a uniform draw at the bounds already.
const MAX_SIGMA_FRACTION: f64 = 100.0;

/// Motor babbling of the Panda (or the iiwa). By default (the thesis's text) each step draws a
/// target for each arm joint from a normal distribution centred on the middle of Table 5.1's
/// range, with a standard deviation of `sigma_fraction` x half the range, clipped to Table 5.1's
/// range; the scene then clips to the official joint limits (Table 5.1 is ~0.07 rad wider at each
/// end). The gripper stays open. [`MotorBabbling::thesis_code`] is the thesis's code's babbling
/// instead: uniform targets over the joint limits, driven by velocity-capped servos.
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
    /// How the targets are drawn (`normal` when absent).
    #[serde(default, skip_serializing_if = "TargetDistribution::is_normal")]
    pub distribution: TargetDistribution,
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
            distribution: TargetDistribution::Normal,
        }
    }
}

impl MotorBabbling {
    /// The babbling of the thesis's code (`cfg_kuka_kinematics.json` in myGym): each step a
    /// target drawn uniformly over each joint's limits, sent to servos capped at 2 rad/s
    /// ([`ServoConfig::thesis_code`]). Its environment step was 10 PyBullet steps of 1/240 s; ours
    /// is `substeps` x `timestep_s` of the scene, 10 x 1/240 s by default: the same 41.7 ms, so a
    /// joint moves at most 2 x 10/240 = 0.0833 rad per step, as there. (The cap is a speed: a
    /// scene with another step duration moves the joints cap x its duration per step.) For the
    /// iiwa, whose babbling that config was, `joints` has the seven arm joints and no gripper.
    pub fn thesis_code(robot: Robot) -> Self {
        let (min_rad, max_rad, scene) = match robot {
            Robot::Panda => (PANDA_MIN_RAD.to_vec(), PANDA_MAX_RAD.to_vec(), SceneConfig::panda()),
            Robot::Iiwa14 => (IIWA14_MIN_RAD.to_vec(), IIWA14_MIN_RAD.map(|v| -v).to_vec(), SceneConfig::iiwa(0)),
        };
        MotorBabbling {
            min_rad,
            max_rad,
            scene: SceneConfig { servo: Some(ServoConfig::thesis_code()), ..scene },
            distribution: TargetDistribution::Uniform,
            ..MotorBabbling::default()
        }
    }
}

/// The babbling layout of a robot: experiment 1's for the Panda; for the iiwa the same groups with
/// its seven joints (`joints`, `effector_position`; actions a_0..a_6).
fn babbling_layout(robot: Robot) -> Layout {
    match robot {
        Robot::Panda => Layout::experiment_1(),
        Robot::Iiwa14 => {
            let n = robot.joint_count();
            Layout {
                state: vec![
                    Group::indexed(groups::JOINTS, "theta_", n, FeatureKind::Joint, "rad"),
                    Group::suffixed(groups::EFFECTOR_POSITION, "ef_", &["x", "y", "z"], FeatureKind::Position, "m"),
                ],
                action: vec![Group::indexed(groups::JOINTS, "a_", n, FeatureKind::Joint, "rad")],
                command: vec![Group::indexed(groups::JOINTS_COMMANDED, "cmd_", n, FeatureKind::Joint, "rad")],
            }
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
        babbling_layout(self.scene.robot)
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
        // Either robot babbles; the scene's own checks apply.
        f.scene(&self.scene, self.scene.robot, None)?;
        let n = self.scene.robot.joint_count();
        // The default bounds (Table 5.1) are the Panda's: on the iiwa, the robot is what changed.
        let panda = Robot::Panda.joint_count();
        if self.scene.robot != Robot::Panda && self.min_rad.len() == panda && self.max_rad.len() == panda {
            return Err(f.error(
                "scene.robot",
                format!("the {} has {n} joints; min_rad and max_rad give the Panda's {panda}", self.scene.robot),
            ));
        }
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
            .map(|(&lo, &hi)| match self.distribution {
                TargetDistribution::Normal => {
                    let sigma = (0.5 * (hi - lo) * self.sigma_fraction).max(1e-12);
                    Target::Normal(Normal::new(0.5 * (lo + hi), sigma).expect("finite sigma"), lo, hi)
                }
                TargetDistribution::Uniform => Target::Uniform(lo, hi),
            })
            .collect();
        let gripper_m = (self.scene.robot == Robot::Panda).then_some(self.gripper_m);
        Box::new(Babbler { dists, gripper_m, rng })
    }
}

/// One arm joint's target distribution.
enum Target {
    /// Normal, clipped to `[lo, hi]`.
    Normal(Normal<f64>, f64, f64),
    /// Uniform over `[lo, hi]`.
    Uniform(f64, f64),
}

struct Babbler {
    dists: Vec<Target>,
    /// The Panda's gripper opening, held; `None` for the iiwa.
    gripper_m: Option<f64>,
    rng: ChaCha8Rng,
}

impl Policy for Babbler {
    fn act(&mut self, _scene: &mut Scene, _obs: &Observation) -> Option<Action> {
        let rng = &mut self.rng;
        let mut q: Vec<f64> = self
            .dists
            .iter()
            .map(|t| match *t {
                Target::Normal(d, lo, hi) => d.sample(rng).clamp(lo, hi),
                Target::Uniform(lo, hi) => rng.random_range(lo..=hi),
            })
            .collect();
        q.extend(self.gripper_m);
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
