//! What the scene reports: the observation after a reset or a step, the state vector of a
//! layout drawn from it, and a step's outcome.

use crate::SimError;
use causarm_layout::Layout;

/// The state of one cube.
#[derive(Debug, Clone, PartialEq)]
pub struct CubeState {
    /// Centre position (m, world frame).
    pub position_m: [f64; 3],
    /// Orientation as extrinsic XYZ Euler angles (rad).
    pub rotation_rad: [f64; 3],
    /// Orientation as a unit quaternion `[w, x, y, z]`.
    pub quat: [f64; 4],
    /// RGB colour in [0, 1].
    pub colour: [f64; 3],
}

/// What the arm can observe of the world after a step or a reset.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Simulated time (s).
    pub time_s: f64,
    /// Joint coordinates: the arm's (rad), then for the Panda the gripper opening (m).
    pub joints: Vec<f64>,
    /// The effector point `ef` (m, world frame): the Panda TCP, the iiwa magnet face.
    pub effector_position_m: [f64; 3],
    /// The effector frame's orientation, extrinsic XYZ Euler (rad).
    pub effector_rotation_rad: [f64; 3],
    /// Whether the magnet is switched on. This is the state `mgt`: 1 from the step that switched it
    /// on until the step that switched it off, whether or not a cube is held.
    pub magnet_on: bool,
    /// The cube the magnet holds, if any.
    pub held_cube: Option<usize>,
    /// The cubes, in scene order.
    pub cubes: Vec<CubeState>,
}

impl Observation {
    /// The state vector of `layout`, group by group. The group names are those of
    /// [`Layout::experiment_1`] and its siblings: `joints`, `effector_position`,
    /// `effector_rotation`, `magnet`, `object_*` (the first cube) and `object1_*`, `object2_*`.
    pub fn state(&self, layout: &Layout) -> Result<Vec<f64>, SimError> {
        use causarm_layout::groups::*;
        let mut out = Vec::with_capacity(layout.state_dim());
        for group in &layout.state {
            let missing = || SimError::MissingObject { kind: "state group source for", name: group.name.clone() };
            let cube = |i: usize| self.cubes.get(i).ok_or_else(missing);
            match group.name.as_str() {
                JOINTS => out.extend_from_slice(&self.joints),
                EFFECTOR_POSITION => out.extend_from_slice(&self.effector_position_m),
                EFFECTOR_ROTATION => out.extend_from_slice(&self.effector_rotation_rad),
                MAGNET => out.push(if self.magnet_on { 1.0 } else { 0.0 }),
                OBJECT_POSITION | OBJECT1_POSITION => out.extend_from_slice(&cube(0)?.position_m),
                OBJECT_ROTATION | OBJECT1_ROTATION => out.extend_from_slice(&cube(0)?.rotation_rad),
                OBJECT_COLOUR | OBJECT1_COLOUR => out.extend_from_slice(&cube(0)?.colour),
                OBJECT2_POSITION => out.extend_from_slice(&cube(1)?.position_m),
                OBJECT2_ROTATION => out.extend_from_slice(&cube(1)?.rotation_rad),
                OBJECT2_COLOUR => out.extend_from_slice(&cube(1)?.colour),
                _ => return Err(missing()),
            }
            if out.len() != layout.state_range(&group.name).map_or(0, |r| r.end) {
                return Err(SimError::Config {
                    field: "layout",
                    reason: format!(
                        "group `{}` has {} columns, the scene gives another count",
                        group.name,
                        group.len()
                    ),
                });
            }
        }
        Ok(out)
    }
}

/// What one step did: the recorded action a(t).
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// The observation after the step, s(t+1).
    pub observation: Observation,
    /// The achieved joint change theta(t+1) - theta(t): the thesis's action a(t).
    pub achieved: Vec<f64>,
    /// The commanded change (target, clipped to the joint limits, minus theta(t)).
    pub commanded: Vec<f64>,
    /// a_mgt in {-1, 0, +1}.
    pub magnet_switch: f64,
}
