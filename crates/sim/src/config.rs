//! Scene configuration: plain data, validated once when a [`Scene`](crate::Scene) is built.

use crate::scene::place_cubes;
use crate::{ServoConfig, SimError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The two robots of the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Robot {
    /// Franka Emika Panda: 7 revolute joints and a two-finger gripper (experiment 1).
    Panda,
    /// KUKA LBR iiwa 14 R820 with a switchable magnet at the flange (experiments 2 and 3).
    Iiwa14,
}

impl Robot {
    /// The robot's name as used in configs and dataset metadata.
    pub fn name(self) -> &'static str {
        match self {
            Robot::Panda => "panda",
            Robot::Iiwa14 => "iiwa14",
        }
    }

    /// The embedded MJCF of the robot alone (base at the world origin, world z = 0 the table top).
    pub fn mjcf(self) -> &'static str {
        match self {
            Robot::Panda => include_str!("../../../assets/robots/panda.xml"),
            Robot::Iiwa14 => include_str!("../../../assets/robots/iiwa14.xml"),
        }
    }

    /// Whether the robot carries the magnet.
    pub fn has_magnet(self) -> bool {
        matches!(self, Robot::Iiwa14)
    }

    /// Number of values in `joints` (the Panda's includes the gripper opening).
    pub fn joint_count(self) -> usize {
        match self {
            Robot::Panda => 8,
            Robot::Iiwa14 => 7,
        }
    }

    /// The default start configuration (rad; the Panda's last value is the gripper opening in m).
    pub fn home_joints(self) -> Vec<f64> {
        match self {
            // Franka's "ready" pose, gripper open.
            Robot::Panda => vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04],
            // Facing the table half y > 0, the magnet above it and pointing down.
            Robot::Iiwa14 => vec![std::f64::consts::FRAC_PI_2, 0.5, 0.0, -1.4, 0.0, 1.2, 0.0],
        }
    }
}

impl fmt::Display for Robot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Robot {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "panda" | "franka_panda" => Ok(Robot::Panda),
            "iiwa14" | "iiwa" | "kuka_iiwa14" => Ok(Robot::Iiwa14),
            other => Err(SimError::UnknownRobot(other.to_owned())),
        }
    }
}

/// The most physics substeps one environment step may take.
pub const MAX_SUBSTEPS: u32 = 10_000;

/// The cube masses a scene accepts (kg): from 1 g (MuJoCo refuses a body whose mass or inertia
/// is nearly zero) to the iiwa 14's payload.
pub const CUBE_MASS_KG: [f64; 2] = [0.001, 14.0];

/// The table top's extent in x (m, world frame): cube centres must lie on it.
pub const TABLE_X_M: [f64; 2] = [-1.0, 1.0];

/// The table top's extent in y (m, world frame).
pub const TABLE_Y_M: [f64; 2] = [-0.75, 1.25];

/// Everything that defines a scene. Plain public fields; [`SceneConfig::validate`] checks them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Which robot.
    pub robot: Robot,
    /// Number of cubes on the table: 0, 1 or 2.
    pub cubes: usize,
    /// Cube edge length (m).
    pub cube_size_m: f64,
    /// Cube mass (kg).
    pub cube_mass_kg: f64,
    /// Range of cube centre x on the table (m, world frame).
    pub cube_area_x_m: [f64; 2],
    /// Range of cube centre y on the table (m, world frame).
    pub cube_area_y_m: [f64; 2],
    /// Least clearance between two cubes' bounding circles (m).
    pub cube_gap_m: f64,
    /// Start configuration of `joints` after a reset; `None` takes [`Robot::home_joints`].
    pub start_joints: Option<Vec<f64>>,
    /// Physics time step (s). The thesis: 1/240 s.
    pub timestep_s: f64,
    /// Physics substeps per environment step. The thesis: 10.
    pub substeps: u32,
    /// The magnet attaches a cube whose centre is within this distance of the magnet face (m).
    pub magnet_reach_m: f64,
    /// A body farther than this from the origin, or below z = -this/3, means the physics went
    /// wrong or a cube fell off the table: the episode ends.
    pub workspace_radius_m: f64,
    /// Velocity-capped servos for the arm's joints, as the thesis's code had them (see
    /// [`ServoConfig`]); `None` (the default) keeps the MJCF's position servos.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo: Option<ServoConfig>,
    /// Indices into `joints` of joints locked at their start angle, as rigid as a weld: after
    /// every physics substep the joint is put back at that angle, at rest relative to its parent
    /// link, so its angle and its achieved action never change and no command moves it (the
    /// thesis's experiment 2 never used joint 7: "theta_6 = 0.0 throughout"). Empty (the
    /// default): every joint follows its command.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub locked_joints: Vec<usize>,
}

impl SceneConfig {
    /// Experiment 1's scene: the Panda alone.
    pub fn panda() -> Self {
        SceneConfig { robot: Robot::Panda, cubes: 0, ..Self::iiwa(0) }
    }

    /// The iiwa with its magnet and `cubes` cubes on the table in front of it (experiments 2, 3).
    pub fn iiwa(cubes: usize) -> Self {
        SceneConfig {
            robot: Robot::Iiwa14,
            cubes,
            cube_size_m: 0.05,
            cube_mass_kg: 0.1,
            cube_area_x_m: [-0.35, 0.35],
            cube_area_y_m: [0.45, 0.7],
            cube_gap_m: 0.03,
            start_joints: None,
            timestep_s: 1.0 / 240.0,
            substeps: 10,
            magnet_reach_m: 0.05,
            workspace_radius_m: 3.0,
            servo: None,
            locked_joints: Vec::new(),
        }
    }

    /// Duration of one environment step (s).
    pub fn step_duration_s(&self) -> f64 {
        self.timestep_s * f64::from(self.substeps)
    }

    /// The start configuration.
    pub fn start_joints(&self) -> Vec<f64> {
        self.start_joints.clone().unwrap_or_else(|| self.robot.home_joints())
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field, reason: String| Err(SimError::Config { field, reason });
        if self.cubes > 2 {
            return bad("cubes", format!("{} cubes asked for; the scene holds 0, 1 or 2", self.cubes));
        }
        if !(self.timestep_s.is_finite() && self.timestep_s > 0.0 && self.timestep_s <= 0.05) {
            return bad("timestep_s", format!("{} s is not in (0, 0.05]", self.timestep_s));
        }
        if !(1..=MAX_SUBSTEPS).contains(&self.substeps) {
            return bad("substeps", format!("{} is not in [1, {MAX_SUBSTEPS}]", self.substeps));
        }
        if !(self.cube_size_m.is_finite() && self.cube_size_m > 0.005 && self.cube_size_m < 0.3) {
            return bad("cube_size_m", format!("{} m is not in (0.005, 0.3)", self.cube_size_m));
        }
        let [m0, m1] = CUBE_MASS_KG;
        if !(self.cube_mass_kg.is_finite() && self.cube_mass_kg >= m0 && self.cube_mass_kg <= m1) {
            return bad("cube_mass_kg", format!("{} kg is not in [{m0}, {m1}]", self.cube_mass_kg));
        }
        for (field, r, table) in
            [("cube_area_x_m", self.cube_area_x_m, TABLE_X_M), ("cube_area_y_m", self.cube_area_y_m, TABLE_Y_M)]
        {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return bad(field, format!("{r:?} is not an interval"));
            }
            if r[0] < table[0] || r[1] > table[1] {
                return bad(field, format!("{r:?} reaches off the table top, {table:?}"));
            }
        }
        if !(self.cube_gap_m.is_finite() && self.cube_gap_m >= 0.0) {
            return bad("cube_gap_m", format!("{} m must be >= 0", self.cube_gap_m));
        }
        if !(self.magnet_reach_m.is_finite() && self.magnet_reach_m > 0.0) {
            return bad("magnet_reach_m", format!("{} m must be positive", self.magnet_reach_m));
        }
        if !(self.workspace_radius_m.is_finite() && self.workspace_radius_m > 1.5) {
            return bad(
                "workspace_radius_m",
                format!("{} m must exceed the arm's reach (1.5 m)", self.workspace_radius_m),
            );
        }
        if let Some(start) = &self.start_joints {
            if start.len() != self.robot.joint_count() {
                return bad(
                    "start_joints",
                    format!("{} values for {}, which has {}", start.len(), self.robot, self.robot.joint_count()),
                );
            }
            if let Some(v) = start.iter().find(|v| !v.is_finite()) {
                return bad("start_joints", format!("{v} is not finite"));
            }
        }
        if let Some(servo) = &self.servo {
            servo.validate()?;
        }
        let joints = self.robot.joint_count();
        if let Some(j) = self.locked_joints.iter().find(|&&j| j >= joints) {
            return bad("locked_joints", format!("joint {j} does not exist ({} has joints 0..{joints})", self.robot));
        }
        if let Some((k, j)) = self.locked_joints.iter().enumerate().find(|(k, j)| self.locked_joints[..*k].contains(j))
        {
            return bad("locked_joints", format!("joint {j} is listed twice (entry {k})"));
        }
        // A placement that cannot succeed is a config error, found now rather than at a reset.
        place_cubes(self, &mut ChaCha8Rng::seed_from_u64(0))?;
        Ok(())
    }
}
