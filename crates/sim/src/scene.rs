//! The scene: a robot, a table and cubes in MuJoCo, with an explicit reset, step and observe.

use crate::chain::ArmChain;
use crate::rotation::{euler_xyz_from_mat, euler_xyz_from_quat, mat_from_quat, mat_t_mul_vec, quat_conj, quat_mul};
use crate::servo::Servos;
use crate::{Robot, SceneConfig, SimError};
use causarm_layout::Layout;
use mujoco_rs::mujoco_c::mjtWarning;
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Once;

mod snapshot;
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

const ENV_CONTYPE: &str = r#"contype="1" conaffinity="1""#;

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

    /// Puts the world in a random start state drawn from `seed`: the arm at its start
    /// configuration, cubes at random non-overlapping poses (random yaw) with random colours, the
    /// magnet off. The same seed gives the same state, bit for bit.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let poses = place_cubes(&self.config, &mut rng)?;
        self.colours = (0..self.config.cubes).map(|_| [rng.random(), rng.random(), rng.random()]).collect();

        self.data.reset();
        let start = self.clip(&self.config.start_joints());
        let ids = &self.ids;
        {
            let qpos = self.data.qpos_mut();
            for (j, &q) in start.iter().enumerate() {
                qpos[ids.qpos[j]] = q;
            }
            for (i, (xy, yaw)) in poses.iter().enumerate() {
                let a = ids.cube_qpos[i];
                qpos[a..a + 3].copy_from_slice(&[xy[0], xy[1], self.config.cube_size_m / 2.0]);
                qpos[a + 3..a + 7].copy_from_slice(&[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]);
            }
        }
        self.set_targets(&start);
        // SAFETY: only the colour of existing geoms changes; no size or address does.
        let rgba = unsafe { self.data.model_mut().geom_rgba_mut() };
        for (i, c) in self.colours.iter().enumerate() {
            rgba[self.ids.cube_geoms[i]] = [c[0] as f32, c[1] as f32, c[2] as f32, 1.0];
        }
        self.magnet_on = false;
        self.held = None;
        self.data.forward();
        self.warnings_at_reset = self.warning_count();
        Ok(self.observe())
    }

    /// Sets the servo targets and the magnet, runs the configured number of physics substeps,
    /// and returns s(t+1) with the action achieved. A joint of the config's `locked_joints` stays
    /// at its start angle, whatever the command (see [`SceneConfig::locked_joints`]). An unstable
    /// simulation is an error; the scene must then be reset.
    pub fn step(&mut self, command: &Command<'_>) -> Result<StepOutcome, SimError> {
        let n = self.ids.qpos.len();
        let values = match command.joints {
            JointTarget::Absolute(v) | JointTarget::Delta(v) => v,
        };
        if values.len() != n {
            return Err(SimError::CommandSize { expected: n, got: values.len() });
        }
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SimError::NonFiniteCommand { index, value });
        }
        let before = self.joints();
        let mut target: Vec<f64> = match command.joints {
            JointTarget::Absolute(v) => self.clip(v),
            JointTarget::Delta(d) => self.clip(&before.iter().zip(d).map(|(q, d)| q + d).collect::<Vec<_>>()),
        };
        self.locked.iter().for_each(|&(j, q)| target[j] = q);
        self.set_targets(&target);

        let magnet_switch = if self.ids.magnet_body.is_some() { command.magnet } else { MagnetSwitch::Keep };
        match magnet_switch {
            MagnetSwitch::On => self.magnet_on = true,
            MagnetSwitch::Off => {
                self.magnet_on = false;
                self.release();
            }
            MagnetSwitch::Keep => {}
        }
        for _ in 0..self.config.substeps {
            if self.magnet_on && self.held.is_none() {
                self.try_attach();
            }
            if let Some(servos) = &self.servos {
                servos.set_controls(&mut self.data, &target);
            }
            self.data.step();
            self.hold();
        }
        // mj_step leaves positions-dependent quantities one substep behind qpos; refresh them so
        // the observation is of the state the arm is actually in.
        self.data.kinematics();
        self.check_stable()?;

        let observation = self.observe();
        let achieved = observation.joints.iter().zip(&before).map(|(a, b)| a - b).collect();
        let commanded = target.iter().zip(&before).map(|(t, b)| t - b).collect();
        Ok(StepOutcome { observation, achieved, commanded, magnet_switch: magnet_switch.value() })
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

    /// The arm's closed-form kinematics (FK and Jacobian of the effector without a MuJoCo call),
    /// what [`Scene::solve_ik`] uses; it agrees with [`Scene::effector_pose`] and
    /// [`Scene::effector_jacobian`] to ~1e-15.
    pub fn chain(&self) -> &ArmChain {
        &self.chain
    }

    /// Forward kinematics of the effector point for a `joints` configuration (m, world frame),
    /// computed by MuJoCo on a scratch copy of the scene (the reference; [`Scene::chain`] is the
    /// fast path).
    pub fn effector_position(&mut self, joints: &[f64]) -> [f64; 3] {
        self.set_scratch(joints);
        self.scratch.kinematics();
        self.scratch.site_xpos()[self.ids.ef_site]
    }

    /// The effector frame (position, row-major rotation matrix) for a `joints` configuration.
    pub fn effector_pose(&mut self, joints: &[f64]) -> ([f64; 3], [f64; 9]) {
        self.set_scratch(joints);
        self.scratch.kinematics();
        (self.scratch.site_xpos()[self.ids.ef_site], self.scratch.site_xmat()[self.ids.ef_site])
    }

    /// The effector site's Jacobian at a `joints` configuration: translational and rotational,
    /// each 3 x joints row-major (columns in `joints` order).
    pub fn effector_jacobian(&mut self, joints: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.set_scratch(joints);
        self.scratch.kinematics();
        self.scratch.com_pos();
        let (jacp, jacr) = self.scratch.jac_site(true, true, self.ids.ef_site);
        let nv = self.scratch.model().ffi().nv as usize;
        let pick = |full: &[f64]| -> Vec<f64> {
            (0..3).flat_map(|r| self.ids.dof.iter().map(move |&d| full[r * nv + d])).collect()
        };
        (pick(&jacp), pick(&jacr))
    }

    /// Clips a `joints` vector to the joint limits.
    pub fn clip(&self, joints: &[f64]) -> Vec<f64> {
        joints.iter().zip(&self.ids.range).map(|(q, r)| q.clamp(r[0], r[1])).collect()
    }

    /// Puts each locked joint back at its angle, at rest relative to its parent link: a rigid
    /// joint, so that its angle and its achieved action stay exactly what they were.
    fn hold(&mut self) {
        for &(j, q) in &self.locked {
            self.data.qpos_mut()[self.ids.qpos[j]] = q;
            self.data.qvel_mut()[self.ids.dof[j]] = 0.0;
        }
    }

    /// Gives each position servo its target; a velocity servo's control (a speed) starts at 0 and
    /// is set before each substep.
    fn set_targets(&mut self, target: &[f64]) {
        let ctrl = self.data.ctrl_mut();
        for (j, &q) in target.iter().enumerate() {
            let servo = self.servos.as_ref().is_some_and(|s| s.drives(j));
            for &a in &self.ids.actuators[j] {
                ctrl[a] = if servo { 0.0 } else { q };
            }
        }
    }

    fn set_scratch(&mut self, joints: &[f64]) {
        assert_eq!(joints.len(), self.ids.qpos.len(), "joint vector of the wrong size");
        let qpos = self.scratch.qpos_mut();
        for (j, &q) in joints.iter().enumerate() {
            qpos[self.ids.qpos[j]] = q;
        }
    }

    /// Attaches the nearest cube whose centre is within reach of the magnet face.
    fn try_attach(&mut self) {
        let face = self.data.site_xpos()[self.ids.ef_site];
        let nearest = self
            .ids
            .cube_bodies
            .iter()
            .enumerate()
            .map(|(i, &b)| (i, dist(self.data.xpos()[b], face)))
            .filter(|&(_, d)| d <= self.config.magnet_reach_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((cube, _)) = nearest else { return };
        let magnet = self.ids.magnet_body.expect("only called with a magnet");
        let body = self.ids.cube_bodies[cube];
        let (p_mag, q_mag) = (self.data.xpos()[magnet], self.data.xquat()[magnet]);
        let (p_cube, q_cube) = (self.data.xpos()[body], self.data.xquat()[body]);
        // The weld holds body2 (the cube) at relpose in body1's (the magnet's) frame: write the
        // pose the cube has now, or MuJoCo would pull it to the relative pose it had at qpos0.
        let rel_pos =
            mat_t_mul_vec(&mat_from_quat(q_mag), [p_cube[0] - p_mag[0], p_cube[1] - p_mag[1], p_cube[2] - p_mag[2]]);
        let rel_quat = quat_mul(quat_conj(q_mag), q_cube);
        let weld = self.ids.welds[cube];
        // SAFETY: eq_data is numeric data of an existing equality; no size or address changes.
        let eq_data = unsafe { self.data.model_mut().eq_data_mut() };
        let d = &mut eq_data[weld];
        d[0..3].copy_from_slice(&[0.0; 3]);
        d[3..6].copy_from_slice(&rel_pos);
        d[6..10].copy_from_slice(&rel_quat);
        d[10] = 1.0;
        self.data.eq_active_mut()[weld] = true as _;
        self.held = Some(cube);
        tracing::trace!(cube, "magnet attached");
    }

    fn release(&mut self) {
        if let Some(cube) = self.held.take() {
            self.data.eq_active_mut()[self.ids.welds[cube]] = false as _;
            tracing::trace!(cube, "magnet released");
        }
    }

    fn warning_count(&self) -> i64 {
        let w = self.data.warning();
        [mjtWarning::mjWARN_BADQACC, mjtWarning::mjWARN_BADQPOS, mjtWarning::mjWARN_BADQVEL]
            .iter()
            .map(|&k| i64::from(w[k as usize].number))
            .sum()
    }

    fn check_stable(&self) -> Result<(), SimError> {
        let time_s = self.data.time();
        let unstable = |reason: String| Err(SimError::Unstable { time_s, reason });
        if self.data.qpos().iter().chain(self.data.qvel()).any(|v| !v.is_finite()) {
            return unstable("NaN or infinity in the joint state".into());
        }
        if self.warning_count() > self.warnings_at_reset {
            return unstable("MuJoCo reported bad accelerations or state and reset the data".into());
        }
        let r = self.config.workspace_radius_m;
        for (body, p) in self.data.xpos().iter().enumerate().skip(1) {
            if p[0].hypot(p[1]) > r || p[2] > r || p[2] < -r / 3.0 {
                let model = self.data.model();
                let name = model.id_to_name(MjtObjBase::mjOBJ_BODY, body).unwrap_or("?");
                return unstable(format!("body `{name}` left the workspace at {p:?}"));
            }
        }
        Ok(())
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn mj_message(e: &MjModelError) -> String {
    match e {
        MjModelError::LoadFailed(msg) => msg.trim().to_owned(),
        other => format!("{other:?}"),
    }
}

impl Ids {
    fn find(config: &SceneConfig, model: &MjModel) -> Result<Self, SimError> {
        let id = |kind: MjtObjBase, kind_name: &'static str, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| SimError::MissingObject { kind: kind_name, name: name.to_owned() })
        };
        let mut joint_names: Vec<String> = (1..=7).map(|i| format!("joint{i}")).collect();
        let mut actuator_names: Vec<Vec<String>> = (1..=7).map(|i| vec![format!("act{i}")]).collect();
        if config.robot == Robot::Panda {
            joint_names.push("finger_left".into());
            let coupled = model.name_to_id(MjtObjBase::mjOBJ_ACTUATOR, "act_gripper").is_some();
            actuator_names.push(if coupled {
                vec!["act_gripper".into()]
            } else {
                vec!["act_finger_left".into(), "act_finger_right".into()]
            });
        }
        let mut qpos = Vec::new();
        let mut dof = Vec::new();
        let mut range = Vec::new();
        for name in &joint_names {
            let j = id(MjtObjBase::mjOBJ_JOINT, "joint", name)?;
            qpos.push(model.jnt_qposadr()[j] as usize);
            dof.push(model.jnt_dofadr()[j] as usize);
            range.push(model.jnt_range()[j]);
        }
        let actuators = actuator_names
            .iter()
            .map(|names| names.iter().map(|n| id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", n)).collect())
            .collect::<Result<Vec<Vec<usize>>, _>>()?;
        let magnet_body =
            if config.robot.has_magnet() { Some(id(MjtObjBase::mjOBJ_BODY, "body", "magnet")?) } else { None };
        let mut cube_bodies = Vec::new();
        let mut cube_geoms = Vec::new();
        let mut cube_qpos = Vec::new();
        let mut welds = Vec::new();
        for i in 0..config.cubes {
            cube_bodies.push(id(MjtObjBase::mjOBJ_BODY, "body", &format!("cube{i}"))?);
            cube_geoms.push(id(MjtObjBase::mjOBJ_GEOM, "geom", &format!("cube{i}_geom"))?);
            let j = id(MjtObjBase::mjOBJ_JOINT, "joint", &format!("cube{i}_free"))?;
            cube_qpos.push(model.jnt_qposadr()[j] as usize);
            if magnet_body.is_some() {
                welds.push(id(MjtObjBase::mjOBJ_EQUALITY, "equality", &format!("magnet_cube{i}"))?);
            }
        }
        Ok(Ids {
            qpos,
            dof,
            actuators,
            range,
            ef_site: id(MjtObjBase::mjOBJ_SITE, "site", "ef")?,
            magnet_body,
            cube_bodies,
            cube_geoms,
            cube_qpos,
            welds,
        })
    }
}

/// The scene MJCF: the robot's document with the table, the cubes and the magnet welds added.
/// MJCF allows a section (`worldbody`, `equality`) to appear more than once, so the additions are
/// whole sections placed before the closing tag.
fn compose(config: &SceneConfig, robot_mjcf: &str) -> Result<String, SimError> {
    let close = robot_mjcf
        .rfind("</mujoco>")
        .ok_or_else(|| SimError::Mjcf("the robot MJCF has no closing </mujoco> tag".into()))?;
    let h = config.cube_size_m / 2.0;
    let mut extra = String::new();
    extra.push_str("\n  <worldbody>\n");
    extra.push_str(r#"    <light name="scene_light" pos="0 0 3" dir="0 0 -1" directional="true"/>"#);
    extra.push('\n');
    // The table top spans TABLE_X_M x TABLE_Y_M (a test checks the compiled geom against them).
    extra.push_str(&format!(
        r#"    <geom name="table" type="box" size="1.0 1.0 0.025" pos="0 0.25 -0.025" rgba="0.55 0.42 0.3 1" friction="1 0.005 0.0001" {ENV_CONTYPE}/>"#
    ));
    extra.push('\n');
    for i in 0..config.cubes {
        let x = 0.3 * i as f64;
        extra.push_str(&format!(
            r#"    <body name="cube{i}" pos="{x} 0.6 {h}"><freejoint name="cube{i}_free"/><geom name="cube{i}_geom" type="box" size="{h} {h} {h}" mass="{m}" friction="1 0.005 0.0001" {ENV_CONTYPE}/></body>"#,
            m = config.cube_mass_kg
        ));
        extra.push('\n');
    }
    extra.push_str("  </worldbody>\n");
    if config.robot.has_magnet() && config.cubes > 0 {
        extra.push_str("  <equality>\n");
        for i in 0..config.cubes {
            extra.push_str(&format!(
                r#"    <weld name="magnet_cube{i}" body1="magnet" body2="cube{i}" active="false" solref="0.01 1"/>"#
            ));
            extra.push('\n');
        }
        extra.push_str("  </equality>\n");
    }
    let mut xml = String::with_capacity(robot_mjcf.len() + extra.len());
    xml.push_str(&robot_mjcf[..close]);
    xml.push_str(&extra);
    xml.push_str(&robot_mjcf[close..]);
    Ok(xml)
}

/// Random non-overlapping cube positions (x, y) and yaws in the table area.
pub(crate) fn place_cubes(config: &SceneConfig, rng: &mut ChaCha8Rng) -> Result<Vec<([f64; 2], f64)>, SimError> {
    const TRIES: usize = 1000;
    // Cubes are kept apart by their circumscribed circles, so no yaw can make them overlap.
    let min_dist = config.cube_size_m * std::f64::consts::SQRT_2 + config.cube_gap_m;
    let [x0, x1] = config.cube_area_x_m;
    let [y0, y1] = config.cube_area_y_m;
    let mut placed: Vec<([f64; 2], f64)> = Vec::with_capacity(config.cubes);
    let mut tries = 0;
    while placed.len() < config.cubes {
        if tries == TRIES {
            return Err(SimError::CubesDoNotFit {
                cubes: config.cubes,
                size_m: config.cube_size_m,
                x_m: config.cube_area_x_m,
                y_m: config.cube_area_y_m,
                tries,
            });
        }
        tries += 1;
        let p = [rng.random_range(x0..=x1), rng.random_range(y0..=y1)];
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        if placed.iter().all(|(q, _)| (p[0] - q[0]).hypot(p[1] - q[1]) >= min_dist) {
            placed.push((p, yaw));
        }
    }
    Ok(placed)
}
