//! Scene snapshots: the world's whole state as plain data, to continue a simulation bit for bit.

use super::Scene;
use crate::{SceneConfig, SimError};
use mujoco_rs::mujoco_c::{mjNEQDATA, mjtEnableBit};
use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

/// Values per equality constraint in MuJoCo's `eq_data`.
pub const EQ_DATA_LEN: usize = mjNEQDATA as usize;

/// Everything a [`Scene`] needs to continue bit for bit from where it was: MuJoCo's integration
/// state (what `mj_getState(mjSTATE_INTEGRATION)` holds: time, `qpos`, `qvel`, `act`, the
/// history buffers, the warm start, `ctrl`, the applied forces, `eq_active`, the mocap poses,
/// `userdata`, the plugin state), the magnet welds' relative poses (`eq_data`, which the magnet
/// rewrites at each attach), and the scene's own state (magnet switch, held cube, cube colours,
/// the MuJoCo bad-state warnings counted since the last reset).
///
/// Plain data: it serialises with serde (JSON keeps every `f64` bit for bit; a non-finite value
/// cannot be written as JSON, and only an unstable scene has one). Take one with
/// [`Scene::snapshot`], put it back with [`Scene::restore`] into the same scene or into any scene
/// built from the same [`SceneConfig`] (and the same robot MJCF): the following steps are then
/// identical to those after the snapshot, bit for bit. Nothing in it is a random generator: a
/// scene draws randomness only in [`Scene::reset`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneState {
    /// The config of the scene it was taken from; it restores only into a scene of this config.
    pub config: SceneConfig,
    /// Simulated time (s).
    pub time_s: f64,
    /// MuJoCo's generalized coordinates (`nq`).
    pub qpos: Vec<f64>,
    /// Generalized velocities (`nv`).
    pub qvel: Vec<f64>,
    /// Actuator activations (`na`; empty for our position servos).
    pub act: Vec<f64>,
    /// Actuator and sensor delay buffers (`nhistory`; empty in our scenes).
    pub history: Vec<f64>,
    /// The accelerations the constraint solver starts from (`nv`).
    pub qacc_warmstart: Vec<f64>,
    /// Controls: the servo targets (`nu`).
    pub ctrl: Vec<f64>,
    /// Applied generalized forces (`nv`).
    pub qfrc_applied: Vec<f64>,
    /// Applied Cartesian force and torque per body (`nbody`).
    pub xfrc_applied: Vec<[f64; 6]>,
    /// Which equality constraints are active (`neq`): the weld of a held cube.
    pub eq_active: Vec<bool>,
    /// Mocap body positions (`nmocap`; empty in our scenes).
    pub mocap_pos: Vec<[f64; 3]>,
    /// Mocap body orientations (`nmocap`).
    pub mocap_quat: Vec<[f64; 4]>,
    /// User data (`nuserdata`; empty in our scenes).
    pub userdata: Vec<f64>,
    /// Plugin state (`npluginstate`; empty in our scenes).
    pub plugin_state: Vec<f64>,
    /// The model's `eq_data` of every equality (`neq`): a magnet weld's anchor and the cube's pose
    /// relative to the magnet, written when the cube was attached.
    pub eq_data: Vec<[f64; EQ_DATA_LEN]>,
    /// Whether the magnet is switched on.
    pub magnet_on: bool,
    /// The cube the magnet holds, if any.
    pub held_cube: Option<usize>,
    /// RGB colour of each cube in [0, 1] (drawn at the reset).
    pub cube_colours: Vec<[f64; 3]>,
    /// MuJoCo bad-state warnings since the last reset (0 unless the scene went unstable).
    pub warnings_since_reset: i64,
}

impl Scene {
    /// How many snapshots this scene has restored since it was built (a controller that looks
    /// ahead in the simulator restores one per try; one that only observes, none).
    pub fn restores(&self) -> u64 {
        self.restores
    }

    /// The whole state of the world now, to [`restore`](Scene::restore) later, here or in another
    /// scene of the same config. Reads only; the simulation is not disturbed.
    pub fn snapshot(&self) -> SceneState {
        let d = &self.data;
        let model = d.model();
        SceneState {
            config: self.config.clone(),
            time_s: d.time(),
            qpos: d.qpos().to_vec(),
            qvel: d.qvel().to_vec(),
            act: d.act().to_vec(),
            history: d.history().to_vec(),
            qacc_warmstart: d.qacc_warmstart().to_vec(),
            ctrl: d.ctrl().to_vec(),
            qfrc_applied: d.qfrc_applied().to_vec(),
            xfrc_applied: d.xfrc_applied().to_vec(),
            eq_active: d.eq_active().to_vec(),
            mocap_pos: d.mocap_pos().to_vec(),
            mocap_quat: d.mocap_quat().to_vec(),
            userdata: d.userdata().to_vec(),
            plugin_state: d.plugin_state().to_vec(),
            eq_data: model.eq_data().to_vec(),
            magnet_on: self.magnet_on,
            held_cube: self.held,
            cube_colours: self.colours.clone(),
            warnings_since_reset: self.warning_count() - self.warnings_at_reset,
        }
    }

    /// Puts the world back in `state`, taken by [`Scene::snapshot`] from this scene or another
    /// built from the same config: the steps that follow are those that followed the snapshot,
    /// bit for bit, and [`Scene::observe`] gives the observation of that moment.
    ///
    /// A state of another scene is refused and the scene left as it was: another robot, cube
    /// count or config value, or arrays of other lengths (another MJCF), with the field and both
    /// values in the error; so is a state with a non-finite value or an impossible magnet state.
    pub fn restore(&mut self, state: &SceneState) -> Result<(), SimError> {
        self.check_snapshot(state)?;
        self.restores += 1;
        let d = &mut self.data;
        d.set_time(state.time_s);
        d.qpos_mut().copy_from_slice(&state.qpos);
        d.qvel_mut().copy_from_slice(&state.qvel);
        d.act_mut().copy_from_slice(&state.act);
        if !state.history.is_empty() {
            // The delay buffers hold ring cursors; MuJoCo's setter checks them.
            d.set_state(&state.history, MjtState::mjSTATE_HISTORY as u32).map_err(|e| SimError::Snapshot {
                field: "history",
                reason: format!("MuJoCo refused the delay buffers: {e}"),
            })?;
        }
        d.qacc_warmstart_mut().copy_from_slice(&state.qacc_warmstart);
        d.ctrl_mut().copy_from_slice(&state.ctrl);
        d.qfrc_applied_mut().copy_from_slice(&state.qfrc_applied);
        d.xfrc_applied_mut().copy_from_slice(&state.xfrc_applied);
        d.eq_active_mut().copy_from_slice(&state.eq_active);
        d.mocap_pos_mut().copy_from_slice(&state.mocap_pos);
        d.mocap_quat_mut().copy_from_slice(&state.mocap_quat);
        d.userdata_mut().copy_from_slice(&state.userdata);
        d.plugin_state_mut().copy_from_slice(&state.plugin_state);
        // SAFETY: only numeric data of existing equalities and the colour of existing geoms
        // change; no size or address does.
        unsafe { d.model_mut().eq_data_mut() }.copy_from_slice(&state.eq_data);
        let rgba = unsafe { d.model_mut().geom_rgba_mut() };
        for (i, c) in state.cube_colours.iter().enumerate() {
            rgba[self.ids.cube_geoms[i]] = [c[0] as f32, c[1] as f32, c[2] as f32, 1.0];
        }
        self.colours.clone_from(&state.cube_colours);
        self.magnet_on = state.magnet_on;
        self.held = state.held_cube;
        self.warnings_at_reset = self.warning_count() - state.warnings_since_reset;
        // As `step` leaves it: the position-dependent quantities (body and site poses, which the
        // magnet and the observation read) of the restored qpos.
        self.data.kinematics();
        Ok(())
    }

    /// Refuses a state that does not belong to this scene, naming the first field that differs.
    fn check_snapshot(&self, state: &SceneState) -> Result<(), SimError> {
        check_config(&state.config, &self.config)?;
        let d = &self.data;
        let model = d.model();
        let lengths = [
            ("qpos", state.qpos.len(), d.qpos().len()),
            ("qvel", state.qvel.len(), d.qvel().len()),
            ("act", state.act.len(), d.act().len()),
            ("history", state.history.len(), d.history().len()),
            ("qacc_warmstart", state.qacc_warmstart.len(), d.qacc_warmstart().len()),
            ("ctrl", state.ctrl.len(), d.ctrl().len()),
            ("qfrc_applied", state.qfrc_applied.len(), d.qfrc_applied().len()),
            ("xfrc_applied", state.xfrc_applied.len(), d.xfrc_applied().len()),
            ("eq_active", state.eq_active.len(), d.eq_active().len()),
            ("mocap_pos", state.mocap_pos.len(), d.mocap_pos().len()),
            ("mocap_quat", state.mocap_quat.len(), d.mocap_quat().len()),
            ("userdata", state.userdata.len(), d.userdata().len()),
            ("plugin_state", state.plugin_state.len(), d.plugin_state().len()),
            ("eq_data", state.eq_data.len(), model.eq_data().len()),
            ("cube_colours", state.cube_colours.len(), self.colours.len()),
        ];
        for (field, snapshot, scene) in lengths {
            if snapshot != scene {
                return Err(SimError::Snapshot {
                    field,
                    reason: format!("the snapshot has {snapshot} values, this scene {scene}"),
                });
            }
        }
        if model.opt().enableflags & mjtEnableBit::mjENBL_SLEEP as i32 != 0 {
            return Err(SimError::Snapshot {
                field: "config",
                reason: "the model lets bodies sleep, and which trees sleep is not in a snapshot".into(),
            });
        }
        let finite: [(&'static str, Vec<f64>); 15] = [
            ("time_s", vec![state.time_s]),
            ("qpos", state.qpos.clone()),
            ("qvel", state.qvel.clone()),
            ("act", state.act.clone()),
            ("history", state.history.clone()),
            ("qacc_warmstart", state.qacc_warmstart.clone()),
            ("ctrl", state.ctrl.clone()),
            ("qfrc_applied", state.qfrc_applied.clone()),
            ("xfrc_applied", state.xfrc_applied.concat()),
            ("mocap_pos", state.mocap_pos.concat()),
            ("mocap_quat", state.mocap_quat.concat()),
            ("userdata", state.userdata.clone()),
            ("plugin_state", state.plugin_state.clone()),
            ("eq_data", state.eq_data.concat()),
            ("cube_colours", state.cube_colours.concat()),
        ];
        for (field, values) in &finite {
            if let Some((index, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(SimError::Snapshot { field, reason: format!("value {index} is not finite ({v})") });
            }
        }
        if state.warnings_since_reset < 0 {
            return Err(SimError::Snapshot {
                field: "warnings_since_reset",
                reason: format!("{} is negative", state.warnings_since_reset),
            });
        }
        if let Some(c) = state.cube_colours.iter().flatten().find(|c| !(0.0..=1.0).contains(*c)) {
            return Err(SimError::Snapshot { field: "cube_colours", reason: format!("{c} is not in [0, 1]") });
        }
        if state.magnet_on && self.ids.magnet_body.is_none() {
            return Err(SimError::Snapshot {
                field: "magnet_on",
                reason: format!("the {} has no magnet to switch on", self.config.robot),
            });
        }
        if let Some(cube) = state.held_cube {
            let weld = self.ids.welds.get(cube).ok_or_else(|| SimError::Snapshot {
                field: "held_cube",
                reason: format!("cube {cube} cannot be held: the scene has {} magnet welds", self.ids.welds.len()),
            })?;
            if !(state.magnet_on && state.eq_active[*weld]) {
                return Err(SimError::Snapshot {
                    field: "held_cube",
                    reason: format!("cube {cube} is held but the magnet or its weld is off"),
                });
            }
        }
        Ok(())
    }
}

/// Names the first config field in which a snapshot's scene differs from this one. Every field is
/// compared (the destructuring breaks the build when a field is added), the shape first.
fn check_config(snapshot: &SceneConfig, scene: &SceneConfig) -> Result<(), SimError> {
    let SceneConfig {
        robot,
        cubes,
        cube_size_m,
        cube_mass_kg,
        cube_area_x_m,
        cube_area_y_m,
        cube_gap_m,
        start_joints,
        timestep_s,
        substeps,
        magnet_reach_m,
        workspace_radius_m,
        servo,
        locked_joints,
    } = snapshot;
    // Debug prints an f64 so that it reads back to the same bits: equal text is equal values.
    let pairs = [
        ("config.robot", format!("{robot:?}"), format!("{:?}", scene.robot)),
        ("config.cubes", format!("{cubes:?}"), format!("{:?}", scene.cubes)),
        ("config.cube_size_m", format!("{cube_size_m:?}"), format!("{:?}", scene.cube_size_m)),
        ("config.cube_mass_kg", format!("{cube_mass_kg:?}"), format!("{:?}", scene.cube_mass_kg)),
        ("config.cube_area_x_m", format!("{cube_area_x_m:?}"), format!("{:?}", scene.cube_area_x_m)),
        ("config.cube_area_y_m", format!("{cube_area_y_m:?}"), format!("{:?}", scene.cube_area_y_m)),
        ("config.cube_gap_m", format!("{cube_gap_m:?}"), format!("{:?}", scene.cube_gap_m)),
        ("config.start_joints", format!("{start_joints:?}"), format!("{:?}", scene.start_joints)),
        ("config.timestep_s", format!("{timestep_s:?}"), format!("{:?}", scene.timestep_s)),
        ("config.substeps", format!("{substeps:?}"), format!("{:?}", scene.substeps)),
        ("config.magnet_reach_m", format!("{magnet_reach_m:?}"), format!("{:?}", scene.magnet_reach_m)),
        ("config.workspace_radius_m", format!("{workspace_radius_m:?}"), format!("{:?}", scene.workspace_radius_m)),
        ("config.servo", format!("{servo:?}"), format!("{:?}", scene.servo)),
        ("config.locked_joints", format!("{locked_joints:?}"), format!("{:?}", scene.locked_joints)),
    ];
    for (field, snap, this) in pairs {
        if snap != this {
            return Err(SimError::Snapshot { field, reason: format!("the snapshot's is {snap}, this scene's {this}") });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Command, JointTarget, MagnetSwitch};

    /// The snapshot holds all of MuJoCo's integration state: restored into a fresh scene, the
    /// full `mjSTATE_INTEGRATION` vector is the original's, bit for bit.
    #[test]
    fn a_snapshot_holds_all_of_mujocos_integration_state() {
        let spec = MjtState::mjSTATE_INTEGRATION as u32;
        for config in [SceneConfig::panda(), SceneConfig::iiwa(2)] {
            let mut scene = Scene::new(config.clone()).unwrap();
            scene.reset(5).unwrap();
            let delta = vec![0.05; scene.joints().len()];
            for _ in 0..3 {
                scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::On }).unwrap();
            }
            let state = scene.snapshot();
            let mut fresh = Scene::new(config).unwrap();
            fresh.restore(&state).unwrap();
            let bits = |s: &Scene| s.data.state(spec).iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&scene), bits(&fresh));
            assert_eq!(scene.data.model().eq_data(), fresh.data.model().eq_data());
            assert_eq!(scene.data.model().geom_rgba(), fresh.data.model().geom_rgba());
        }
    }
}
