//! One step: servo targets, the magnet switch, the physics substeps with the locked joints held,
//! and the stability check.

use super::{Command, JointTarget, MagnetSwitch, Scene, StepOutcome};
use crate::SimError;
use mujoco_rs::mujoco_c::mjtWarning;
use mujoco_rs::prelude::*;

impl Scene {
    /// Sets the servo targets and the magnet, runs the configured number of physics substeps,
    /// and returns s(t+1) with the action achieved. A joint of the config's `locked_joints` stays
    /// at its start angle, whatever the command (see
    /// [`SceneConfig::locked_joints`](crate::SceneConfig::locked_joints)). An unstable simulation
    /// is an error; the scene must then be reset.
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

    /// Puts each locked joint back at its angle, at rest relative to its parent link: a rigid
    /// joint, so that its angle and its achieved action stay exactly what they were.
    pub(super) fn hold(&mut self) {
        for &(j, q) in &self.locked {
            self.data.qpos_mut()[self.ids.qpos[j]] = q;
            self.data.qvel_mut()[self.ids.dof[j]] = 0.0;
        }
    }

    /// Gives each position servo its target; a velocity servo's control (a speed) starts at 0 and
    /// is set before each substep.
    pub(super) fn set_targets(&mut self, target: &[f64]) {
        let ctrl = self.data.ctrl_mut();
        for (j, &q) in target.iter().enumerate() {
            let servo = self.servos.as_ref().is_some_and(|s| s.drives(j));
            for &a in &self.ids.actuators[j] {
                ctrl[a] = if servo { 0.0 } else { q };
            }
        }
    }

    pub(super) fn warning_count(&self) -> i64 {
        let w = self.data.warning();
        [mjtWarning::mjWARN_BADQACC, mjtWarning::mjWARN_BADQPOS, mjtWarning::mjWARN_BADQVEL]
            .iter()
            .map(|&k| i64::from(w[k as usize].number))
            .sum()
    }

    pub(super) fn check_stable(&self) -> Result<(), SimError> {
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
