//! Velocity-capped joint servos: the arm's joints driven as PyBullet's position motor with
//! `maxVelocity` drives them (what the thesis's own code, myGym on PyBullet, used).
//!
//! Bullet's position motor is a velocity constraint, solved every physics step: the joint is given
//! the velocity `v* = clamp(kp (target - q) / dt + kd (0 - qdot), -v_max, v_max)` (kp, kd:
//! `positionGain`, `velocityGain`; dt the physics step), as far as the motor's force allows. A far
//! target therefore moves the joint at `v_max` from the first physics step on, and a near one is
//! approached geometrically, without the lag of a spring-damper servo.
//!
//! In MuJoCo the same is done here per substep: the scene computes `v*` from the joint's state and
//! the step's target and makes it the control of the joint's actuator, which is turned from the
//! MJCF's position servo into a stiff velocity servo, `force = k (v* - qdot)`, with
//! `k = STIFFNESS x M_jj / dt` (M_jj the joint's inertia at `qpos0`, armature included). The
//! `implicitfast` integrator treats that force implicitly, so the joint reaches `v*` within a
//! substep to about 1 / (1 + STIFFNESS) of the change, whatever the gain. Two alternatives were
//! set aside: rate-limiting the position servo's target per substep keeps that servo's lag
//! (kv / kp = 0.1 s, 2.4 environment steps: 0.2 rad behind at 2 rad/s), and an `intvelocity`
//! actuator integrates a velocity into a position setpoint that the same spring-damper then
//! tracks, with the same lag, besides changing the MJCF.
//!
//! Contacts are the exception to the cap: a joint pushed by the table while its servo drives it
//! can move faster for a step (experiment 1's report histograms the steps against the cap).
//!
//! The servo's torque is limited only when [`ServoConfig::max_torque_nm`] is set. Gravity is
//! compensated outside the actuators (`gravcomp`), so a limit applies to the torque beyond holding
//! the arm up, unlike Bullet's `force`, which also had to hold it. The Panda's gripper keeps its
//! position servo.

use crate::SimError;
use mujoco_rs::mujoco_c::{mjNBIAS, mjNGAIN};
use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

/// The servo's velocity gain as a multiple of a joint's inertia per physics step: the velocity
/// error left after one substep is about 1 / (1 + STIFFNESS) of what it was.
const STIFFNESS: f64 = 200.0;

/// The fastest joint speed accepted (rad/s): far beyond any arm's (the iiwa's fastest joint
/// turns at ~3.1 rad/s).
pub const MAX_JOINT_SPEED_RAD_S: f64 = 100.0;

/// The largest torque cap accepted (N·m): far beyond the iiwa 14's strongest joint (320 N·m).
pub const MAX_SERVO_TORQUE_NM: f64 = 10_000.0;

/// A velocity-capped servo for each arm joint, as PyBullet's position motor with `maxVelocity`
/// (the thesis's code's); part of a [`SceneConfig`](crate::SceneConfig). Without one, the joints
/// keep the MJCF's position servos.
///
/// Before every physics substep each arm joint is given Bullet's target velocity
/// `v* = clamp(position_gain (target - q) / dt - velocity_gain qdot, -max_velocity_rad_s,
/// max_velocity_rad_s)` (dt: the physics timestep), and its actuator, turned into a stiff velocity
/// servo that MuJoCo's `implicitfast` integrator handles implicitly, brings the joint to that speed
/// within the substep. A far target therefore moves a joint by `max_velocity_rad_s` x the step
/// duration in every step, from the first one on and after a reversal; a near one is approached
/// geometrically, without overshoot. (Rate-limiting the position servo's target instead would keep
/// that servo's lag of kv / kp = 0.1 s, 0.2 rad at 2 rad/s.) The Panda's gripper keeps its position
/// servo; gravity stays compensated outside the actuators. A joint pushed by a contact can move
/// past the cap for a step (rare: 17 of 70,000 joint steps in the Panda's babbling of
/// `MotorBabbling::thesis_code`, with the effector near the table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// The joint speed cap (rad/s): Bullet's `maxVelocity`; the thesis's code used 2.
    pub max_velocity_rad_s: f64,
    /// Torque cap of every arm joint (N·m), or `None` for none: Bullet's motor with ample force,
    /// which reaches the capped speed within a physics step. (A cap near the robots' own limits,
    /// 87 / 12 N·m on the Panda, takes two to four environment steps to reverse a joint here,
    /// because the MJCFs give the joints 1.7-2.2 kg·m² of armature, and the speed then overshoots
    /// through the other joints' reactions.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_torque_nm: Option<f64>,
    /// Bullet's `positionGain`: the share of the position error corrected per physics step
    /// (myGym: 0.7).
    pub position_gain: f64,
    /// Bullet's `velocityGain`: the share of the current velocity removed per physics step
    /// (myGym: 0.3).
    pub velocity_gain: f64,
}

impl ServoConfig {
    /// The thesis's code's servo: a 2 rad/s cap, myGym's gains 0.7 and 0.3, no torque cap.
    pub fn thesis_code() -> Self {
        ServoConfig { max_velocity_rad_s: 2.0, max_torque_nm: None, position_gain: 0.7, velocity_gain: 0.3 }
    }

    /// Checks every field; the error names the first bad one (`servo.max_velocity_rad_s`).
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field, reason: String| Err(SimError::Config { field, reason });
        let v = self.max_velocity_rad_s;
        if !(v.is_finite() && v > 0.0 && v <= MAX_JOINT_SPEED_RAD_S) {
            return bad("servo.max_velocity_rad_s", format!("{v} rad/s is not in (0, {MAX_JOINT_SPEED_RAD_S}]"));
        }
        if let Some(t) = self.max_torque_nm.filter(|t| !(t.is_finite() && *t > 0.0 && *t <= MAX_SERVO_TORQUE_NM)) {
            return bad("servo.max_torque_nm", format!("{t} N·m is not in (0, {MAX_SERVO_TORQUE_NM}]"));
        }
        // Bullet's gains are shares of an error per step: above 1 the correction overshoots.
        for (field, g) in [("servo.position_gain", self.position_gain), ("servo.velocity_gain", self.velocity_gain)] {
            if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
                return bad(field, format!("{g} is not in [0, 1]"));
            }
        }
        if self.position_gain == 0.0 {
            return bad("servo.position_gain", "0 would never move a joint toward its target".into());
        }
        Ok(())
    }
}

/// The velocity servos of a built scene: which actuators, joints and dofs they drive.
#[derive(Debug, Clone)]
pub(crate) struct Servos {
    config: ServoConfig,
    /// Per servo-driven `joints` entry: (actuator, qpos address, dof address).
    joints: Vec<(usize, usize, usize)>,
    timestep_s: f64,
}

impl Servos {
    /// Turns the position actuators of the first `arm` entries of `actuators` into velocity
    /// servos in `model` (before any `MjData` of it exists).
    pub(crate) fn install(
        config: &ServoConfig,
        model: &mut MjModel,
        actuators: &[Vec<usize>],
        qpos: &[usize],
        dof: &[usize],
        arm: usize,
    ) -> Result<Self, SimError> {
        let timestep_s = model.ffi().opt.timestep;
        let mut joints = Vec::with_capacity(arm);
        for j in 0..arm {
            let [a] = actuators[j][..] else {
                return Err(SimError::Config {
                    field: "servo",
                    reason: format!("joint {j} has {} actuators; a servo drives one", actuators[j].len()),
                });
            };
            let gain = STIFFNESS * model.dof_m0()[dof[j]] / timestep_s;
            let (ngain, nbias) = (mjNGAIN as usize, mjNBIAS as usize);
            // SAFETY: `a` is an actuator index of this model (found by name), so every address
            // below lies in the arrays of nu (or nu x mjNGAIN / mjNBIAS, nu x 2) entries; only
            // numeric parameters change, no size or address, and no MjData of the model exists yet.
            unsafe {
                let m = model.ffi_mut();
                let gainprm = std::slice::from_raw_parts_mut(m.actuator_gainprm.add(a * ngain), ngain);
                gainprm.fill(0.0);
                gainprm[0] = gain;
                let biasprm = std::slice::from_raw_parts_mut(m.actuator_biasprm.add(a * nbias), nbias);
                biasprm.fill(0.0);
                biasprm[2] = -gain;
                // The control is now a velocity, clamped by the servo itself.
                *m.actuator_ctrllimited.add(a) = false as _;
                *m.actuator_forcelimited.add(a) = config.max_torque_nm.is_some() as _;
                if let Some(t) = config.max_torque_nm {
                    *m.actuator_forcerange.add(2 * a) = -t;
                    *m.actuator_forcerange.add(2 * a + 1) = t;
                }
            }
            joints.push((a, qpos[j], dof[j]));
        }
        Ok(Servos { config: config.clone(), joints, timestep_s })
    }

    /// Whether `joints` entry `j` is servo-driven (its control is a velocity).
    pub(crate) fn drives(&self, j: usize) -> bool {
        j < self.joints.len()
    }

    /// Sets each servo's control to Bullet's target velocity for `target` (indexed like
    /// `joints`), from the joint's state now: call before every substep.
    pub(crate) fn set_controls(&self, data: &mut MjData<Box<MjModel>>, target: &[f64]) {
        let ServoConfig { max_velocity_rad_s: cap, position_gain, velocity_gain, .. } = self.config;
        for (j, &(a, qpos, dof)) in self.joints.iter().enumerate() {
            let (q, qdot) = (data.qpos()[qpos], data.qvel()[dof]);
            let v = position_gain * (target[j] - q) / self.timestep_s - velocity_gain * qdot;
            data.ctrl_mut()[a] = v.clamp(-cap, cap);
        }
    }
}
