//! The scene: a robot, a table and cubes in MuJoCo, with an explicit reset, step and observe.
//!
//! This module holds the commands, the [`Scene`] itself, building it and observing it; the MJCF
//! is composed and its objects found in `mjcf`, the random start state drawn in `reset`, a step
//! run in `step` (with the magnet in `magnet`), kinematics queries answered in `kinematics`,
//! snapshots taken and restored in `snapshot`, and the observation types are in `observation`.

use crate::chain::ArmChain;
use crate::rotation::{euler_xyz_from_mat, euler_xyz_from_quat};
use crate::servo::Servos;
use crate::{SceneConfig, SimError};
use mujoco_rs::prelude::*;
use std::sync::Once;

mod kinematics;
mod magnet;
mod mjcf;
mod observation;
mod reset;
mod snapshot;
mod step;
use mjcf::{compose, mj_message};
pub use observation::{CubeState, Observation, StepOutcome};
pub(crate) use reset::place_cubes;
pub use snapshot::{EQ_DATA_LEN, SceneState};

/// The magnet switch of an action: a_mgt in {-1, 0, +1}.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MagnetSwitch {
    /// Switch off (-1): a held cube is released and falls.
    Off,
    /// Leave as it is (0).
    #[default]
    Keep,
    /// Switch on (+1): the nearest cube within reach is attached, now or as soon as one is.
    On,
}

impl MagnetSwitch {
    /// The recorded value a_mgt.
    pub fn value(self) -> f64 {
        match self {
            MagnetSwitch::Off => -1.0,
            MagnetSwitch::Keep => 0.0,
            MagnetSwitch::On => 1.0,
        }
    }
}

/// Joint targets for the position servos.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointTarget<'a> {
    /// Absolute targets theta*(t+1) (rad; the Panda's last value is the gripper opening, m).
    Absolute(&'a [f64]),
    /// Targets as a change from the current configuration, theta(t) + delta.
    Delta(&'a [f64]),
}

/// One environment command: servo targets and a magnet switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command<'a> {
    /// The joint targets.
    pub joints: JointTarget<'a>,
    /// The magnet switch (ignored by a robot without a magnet, and recorded as 0 there).
    pub magnet: MagnetSwitch,
}

/// Indices into MuJoCo's arrays for the objects the scene uses.
#[derive(Debug, Clone)]
struct Ids {
    /// qpos address of each `joints` entry.
    qpos: Vec<usize>,
    /// dof address of each `joints` entry.
    dof: Vec<usize>,
    /// Actuators driven by each `joints` entry (the Panda's gripper drives both fingers).
    actuators: Vec<Vec<usize>>,
    /// Joint limits of each `joints` entry.
    range: Vec<[f64; 2]>,
    ef_site: usize,
    magnet_body: Option<usize>,
    cube_bodies: Vec<usize>,
    cube_geoms: Vec<usize>,
    cube_qpos: Vec<usize>,
    welds: Vec<usize>,
}

/// A MuJoCo scene. Owns its model and data; cheap to reset, not to build (build one per thread).
pub struct Scene {
    config: SceneConfig,
    data: MjData<Box<MjModel>>,
    /// A second data for kinematics queries (FK, Jacobians) that must not disturb the simulation.
    scratch: MjData<Box<MjModel>>,
    ids: Ids,
    /// The closed-form kinematics of the arm, for the IK.
    chain: ArmChain,
    /// The velocity-capped servos, when the config asks for them.
    servos: Option<Servos>,
    /// The config's `locked_joints`, each with the (clipped) start angle it is held at.
    locked: Vec<(usize, f64)>,
    colours: Vec<[f64; 3]>,
    magnet_on: bool,
    held: Option<usize>,
    warnings_at_reset: i64,
    /// Snapshots restored since the scene was built ([`Scene::restores`]).
    restores: u64,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene").field("config", &self.config).field("time_s", &self.data.time()).finish_non_exhaustive()
    }
}

/// The arm's revolute joints, the first entries of `joints` (the Panda's gripper follows them).
const ARM_JOINTS: usize = 7;

/// MuJoCo prints warnings to stdout and a MUJOCO_LOG.TXT file by default; route them to tracing.
fn route_mujoco_logs() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        fn handler(message: &MjLogMessage) {
            tracing::warn!(target: "mujoco", "{:?}: {}", message.level(), message.subject());
        }
        // SAFETY: `Once` runs this before any Scene of this process exists, so no thread of ours
        // is inside MuJoCo; a program that uses MuJoCo elsewhere must build its first Scene first.
        unsafe { set_log_handler(handler) };
    });
}

impl Scene {
    /// Builds the scene of `config` with the robot's embedded MJCF.
    pub fn new(config: SceneConfig) -> Result<Self, SimError> {
        let mjcf = config.robot.mjcf();
        Self::with_robot_mjcf(config, mjcf)
    }

    /// Builds the scene with a robot MJCF of the caller's (the same names as the embedded ones:
    /// `joint1..7`, actuators `act1..7`, site `ef`, the iiwa's body `magnet`).
    pub fn with_robot_mjcf(config: SceneConfig, robot_mjcf: &str) -> Result<Self, SimError> {
        config.validate()?;
        route_mujoco_logs();
        let xml = compose(&config, robot_mjcf)?;
        let load = || -> Result<Box<MjModel>, SimError> {
            let mut model = MjModel::from_xml_string(&xml).map_err(|e| SimError::Mjcf(mj_message(&e)))?;
            model.opt_mut().timestep = config.timestep_s;
            Ok(Box::new(model))
        };
        let mut model = load()?;
        let ids = Ids::find(&config, &model)?;
        let servos = match &config.servo {
            Some(servo) => Some(Servos::install(servo, &mut model, &ids.actuators, &ids.qpos, &ids.dof, ARM_JOINTS)?),
            None => None,
        };
        let data = MjData::new(model);
        let scratch = MjData::new(load()?);
        let chain = ArmChain::from_model(data.model(), ids.ef_site, &ids.qpos)?;
        let mut scene = Scene {
            colours: vec![[0.5; 3]; config.cubes],
            config,
            data,
            scratch,
            ids,
            chain,
            servos,
            locked: Vec::new(),
            magnet_on: false,
            held: None,
            warnings_at_reset: 0,
            restores: 0,
        };
        let start = scene.clip(&scene.config.start_joints());
        scene.locked = scene.config.locked_joints.iter().map(|&j| (j, start[j])).collect();
        scene.reset(0)?;
        Ok(scene)
    }

    /// The scene's config.
    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// The MuJoCo model (read-only).
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Joint limits of each `joints` entry (rad; the gripper's in m).
    pub fn joint_limits(&self) -> &[[f64; 2]] {
        &self.ids.range
    }

    /// The current state (positions as of the last step or reset).
    pub fn observe(&self) -> Observation {
        let site = self.ids.ef_site;
        let xmat = self.data.site_xmat()[site];
        let cubes = (0..self.config.cubes)
            .map(|i| {
                let body = self.ids.cube_bodies[i];
                let quat = self.data.xquat()[body];
                CubeState {
                    position_m: self.data.xpos()[body],
                    rotation_rad: euler_xyz_from_quat(quat),
                    quat,
                    colour: self.colours[i],
                }
            })
            .collect();
        Observation {
            time_s: self.data.time(),
            joints: self.joints(),
            effector_position_m: self.data.site_xpos()[site],
            effector_rotation_rad: euler_xyz_from_mat(&xmat),
            magnet_on: self.magnet_on,
            held_cube: self.held,
            cubes,
        }
    }

    /// MuJoCo's full generalized coordinates `qpos` now (arm, fingers, cube free joints), e.g. to
    /// start a bare MuJoCo loop on [`Scene::model`] from this scene's state.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Joint coordinates now.
    pub fn joints(&self) -> Vec<f64> {
        let qpos = self.data.qpos();
        self.ids.qpos.iter().map(|&a| qpos[a]).collect()
    }

    /// Clips a `joints` vector to the joint limits.
    pub fn clip(&self, joints: &[f64]) -> Vec<f64> {
        joints.iter().zip(&self.ids.range).map(|(q, r)| q.clamp(r[0], r[1])).collect()
    }
}
