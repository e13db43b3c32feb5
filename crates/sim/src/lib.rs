//! The causarm simulator: a randomizable MuJoCo scene of a robot arm, a table and cubes.
//!
//! A [`Scene`] is built from a validated [`SceneConfig`]: a Franka Panda (7 joints and a gripper,
//! experiment 1) or a KUKA LBR iiwa 14 with a switchable magnet (experiments 2 and 3), and 0, 1 or
//! 2 cubes. Its life is explicit: [`Scene::reset`] draws a start state from a seed,
//! [`Scene::step`] applies one [`Command`] (servo targets and a magnet switch) over N physics
//! substeps and returns the new [`Observation`] with the action achieved, and
//! [`Observation::state`] lays the observation out as the named feature groups of a
//! [`causarm_layout::Layout`]. Kinematics queries ([`Scene::effector_position`],
//! [`Scene::effector_jacobian`], [`Scene::chain`], [`Scene::solve_ik`]) never disturb the
//! simulation; [`Scene::chain`] is the arm's closed-form FK and Jacobian (no MuJoCo call), which
//! the IK uses.
//!
//! [`Scene::snapshot`] takes the whole world state as a plain, serialisable [`SceneState`]
//! (MuJoCo's integration state, the magnet welds and the scene's own state); [`Scene::restore`]
//! puts it back, here or in another scene of the same config, and the steps that follow are the
//! same, bit for bit: for interventions (re-simulate one step from a recorded state) and plan
//! execution. A state of another scene is refused, naming the field that differs.
//!
//! Conventions: world z = 0 is the table top and the robot base stands at the origin; lengths in
//! m, angles in rad; orientations are extrinsic XYZ Euler angles `[rx, ry, rz]` (see
//! [`rotation`]). The same seed and the same commands give bit-identical observations. This crate
//! spawns no threads: build one scene per worker.
//!
//! By default the joints are the MJCF's position servos. A [`ServoConfig`] in the scene config
//! drives the arm's joints as the thesis's code's PyBullet motors instead: a speed cap (2 rad/s
//! there), so that a far target moves a joint by cap x step duration per step.
//!
//! The magnet (iiwa only) is one weld equality per cube, inactive in the MJCF. Switching it on
//! attaches the nearest cube whose centre is within `magnet_reach_m` (0.05 m) of the magnet
//! face, now or at the first substep one comes within reach; the weld is first given the cube's
//! current pose relative to the magnet, so the cube does not jump. Switching it off releases the
//! cube, which falls. The state `mgt` is 1 while the magnet is switched on, held cube or not.
//!
//! ```
//! use causarm_layout::Layout;
//! use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneConfig};
//!
//! let mut scene = Scene::new(SceneConfig::iiwa(1))?;
//! let start = scene.reset(7)?;
//! let delta = [0.05, 0.0, 0.0, -0.05, 0.0, 0.0, 0.0];
//! let out = scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::Keep })?;
//! // The servo moves the joint toward its target; 42 ms do not take it all the way.
//! assert!(out.achieved[0] > 0.0 && out.achieved[0] <= 0.05 + 1e-9);
//! let state = out.observation.state(&Layout::experiment_2())?;
//! assert_eq!(state.len(), 23);
//! assert_eq!(start.cubes[0].colour, out.observation.cubes[0].colour);
//!
//! // Save the world, try something, and go back to where it was.
//! let saved = scene.snapshot();
//! let tried = scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::On })?;
//! scene.restore(&saved)?;
//! assert_eq!(scene.observe(), out.observation);
//! let again = scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::On })?;
//! assert_eq!(again.observation, tried.observation);
//! # Ok::<(), causarm_sim::SimError>(())
//! ```
#![deny(missing_docs)]

mod chain;
mod config;
mod error;
mod ik;
#[cfg(feature = "render")]
pub mod render;
pub mod rotation;
mod scene;
mod servo;

pub use chain::ArmChain;
pub use config::{CUBE_MASS_KG, MAX_SUBSTEPS, Robot, SceneConfig, TABLE_X_M, TABLE_Y_M};
pub use error::SimError;
pub use ik::{IkOptions, IkSolution, IkTarget};
pub use scene::{
    Command, CubeState, EQ_DATA_LEN, JointTarget, MagnetSwitch, Observation, Scene, SceneState, StepOutcome,
};
pub use servo::{MAX_JOINT_SPEED_RAD_S, MAX_SERVO_TORQUE_NM, ServoConfig};
