//! Closed-form kinematics of the serial chain from the world to the effector site, read once from
//! the compiled MuJoCo model: forward kinematics and the geometric Jacobian without a MuJoCo call
//! or a heap allocation, for the IK's inner loop. [`Scene::effector_pose`](crate::Scene::effector_pose)
//! and [`Scene::effector_jacobian`](crate::Scene::effector_jacobian) stay the MuJoCo reference
//! (`tests/kinematics.rs` checks the two against each other).

use crate::SimError;
use mujoco_rs::prelude::*;

/// The most joints the chain from the world to the effector may hold.
const MAX_CHAIN_JOINTS: usize = 16;

/// One step of the chain, applied in order from the world outward: a body's fixed offset from its
/// parent, or one of its joints (MuJoCo's `mj_kinematics` order).
#[derive(Debug, Clone, PartialEq)]
enum Link {
    /// `p += R body_pos; R = R * mat(body_quat)` (`rot` none: the identity).
    Body { pos: [f64; 3], rot: Option<[f64; 9]> },
    /// A hinge about the body's own z axis through its origin (both robots' joints): `R = R Rz`.
    HingeZ { qpos0: f64, index: usize },
    /// Any hinge or slide joint: its anchor and axis in the current body frame, MuJoCo's qpos0 of
    /// its coordinate, and its index in the scene's `joints` vector.
    Joint { slide: bool, anchor: [f64; 3], axis: [f64; 3], qpos0: f64, index: usize },
}

/// The arm's serial chain from the world to the effector site `ef`: forward kinematics and the
/// geometric Jacobian in closed form, in the same world frame and joint order as
/// [`Scene::joints`](crate::Scene::joints). Built once with the scene; see [`Scene::chain`](crate::Scene::chain).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmChain {
    links: Vec<Link>,
    /// The site's offset in its body's frame.
    site_pos: [f64; 3],
    site_rot: [f64; 9],
    /// Length of the `joints` vectors the chain takes.
    joint_count: usize,
}

impl ArmChain {
    /// Reads the chain from the world to `site` out of `model`; `joint_qpos[k]` is the qpos address
    /// of the `joints` entry k. Chain joints not among them stay at qpos0. Only hinge and slide
    /// joints and no mocap body may lie on the chain.
    pub(crate) fn from_model(model: &MjModel, site: usize, joint_qpos: &[usize]) -> Result<Self, SimError> {
        let parent = model.body_parentid();
        let mut bodies = Vec::new();
        let mut body = model.site_bodyid()[site] as usize;
        while body != 0 {
            bodies.push(body);
            body = parent[body] as usize;
        }
        bodies.reverse();
        let unsupported = |what: String| Err(SimError::Mjcf(format!("the chain from the world to site `ef` {what}")));
        let mut links = Vec::new();
        let mut joints = 0;
        for &b in &bodies {
            if model.body_mocapid()[b] >= 0 {
                return unsupported(format!("holds the mocap body {b}"));
            }
            let quat = model.body_quat()[b];
            let rot = if quat == [1.0, 0.0, 0.0, 0.0] { None } else { Some(mat_from_quat(quat)) };
            links.push(Link::Body { pos: model.body_pos()[b], rot });
            let first = model.body_jntadr()[b].max(0) as usize;
            for j in first..first + model.body_jntnum()[b] as usize {
                let slide = match model.jnt_type()[j] {
                    MjtJoint::mjJNT_HINGE => false,
                    MjtJoint::mjJNT_SLIDE => true,
                    other => return unsupported(format!("holds joint {j} of type {other:?} (only hinges and slides)")),
                };
                joints += 1;
                if joints > MAX_CHAIN_JOINTS {
                    return unsupported(format!("has more than {MAX_CHAIN_JOINTS} joints"));
                }
                let adr = model.jnt_qposadr()[j] as usize;
                // A joint outside `joints` stays at qpos0: no motion, no Jacobian column.
                let Some(index) = joint_qpos.iter().position(|&a| a == adr) else { continue };
                let (anchor, axis, qpos0) = (model.jnt_pos()[j], model.jnt_axis()[j], model.qpos0()[adr]);
                links.push(if !slide && anchor == [0.0; 3] && axis == [0.0, 0.0, 1.0] {
                    Link::HingeZ { qpos0, index }
                } else {
                    Link::Joint { slide, anchor, axis, qpos0, index }
                });
            }
        }
        Ok(ArmChain {
            links,
            site_pos: model.site_pos()[site],
            site_rot: mat_from_quat(model.site_quat()[site]),
            joint_count: joint_qpos.len(),
        })
    }

    /// The effector frame for a `joints` configuration: position (m, world frame) and row-major
    /// rotation matrix, as MuJoCo's `site_xpos` / `site_xmat` (to ~1e-15).
    pub fn pose(&self, joints: &[f64]) -> ([f64; 3], [f64; 9]) {
        self.walk(joints, |_, _, _, _| ())
    }

    /// The effector point for a `joints` configuration (m, world frame).
    pub fn position(&self, joints: &[f64]) -> [f64; 3] {
        self.pose(joints).0
    }

    /// The effector frame and its geometric Jacobian at `joints`: `columns[k]` receives
    /// `d(position, rotation) / d joints[k]` as `[vx, vy, vz, wx, wy, wz]` (a hinge: axis x (p_ef -
    /// anchor), axis; a slide: axis, 0; a joint off the chain: 0). `columns` has one entry per joint.
    pub fn pose_and_jacobian(&self, joints: &[f64], columns: &mut [[f64; 6]]) -> ([f64; 3], [f64; 9]) {
        assert_eq!(columns.len(), self.joint_count, "one Jacobian column per joint");
        columns.fill([0.0; 6]);
        let mut found = [(0usize, false, [0.0; 3], [0.0; 3]); MAX_CHAIN_JOINTS];
        let mut count = 0;
        let (p, r) = self.walk(joints, |index, slide, axis, anchor| {
            found[count] = (index, slide, axis, anchor);
            count += 1;
        });
        for &(index, slide, w, x) in &found[..count] {
            columns[index] = if slide {
                [w[0], w[1], w[2], 0.0, 0.0, 0.0]
            } else {
                let v = cross(w, [p[0] - x[0], p[1] - x[1], p[2] - x[2]]);
                [v[0], v[1], v[2], w[0], w[1], w[2]]
            };
        }
        (p, r)
    }

    /// Forward kinematics, reporting each moving joint's `joints` index, type, world axis and world
    /// anchor to `joint`.
    fn walk(&self, joints: &[f64], mut joint: impl FnMut(usize, bool, [f64; 3], [f64; 3])) -> ([f64; 3], [f64; 9]) {
        assert_eq!(joints.len(), self.joint_count, "joint vector of the wrong size");
        let mut p = [0.0; 3];
        let mut r = IDENTITY;
        for link in &self.links {
            match *link {
                Link::Body { pos, rot } => {
                    p = add(p, mat_vec(&r, pos));
                    if let Some(rot) = rot {
                        r = mat_mul(&r, &rot);
                    }
                }
                Link::HingeZ { qpos0, index } => {
                    let (s, c) = (joints[index] - qpos0).sin_cos();
                    // R Rz: the x and y columns turn, the z column (the axis) stays.
                    for row in 0..3 {
                        let (x, y) = (r[3 * row], r[3 * row + 1]);
                        r[3 * row] = c * x + s * y;
                        r[3 * row + 1] = c * y - s * x;
                    }
                    joint(index, false, [r[2], r[5], r[8]], p);
                }
                Link::Joint { slide, anchor, axis, qpos0, index } => {
                    let angle = joints[index] - qpos0;
                    let w = mat_vec(&r, axis);
                    let x = add(p, mat_vec(&r, anchor));
                    if slide {
                        p = add(p, [w[0] * angle, w[1] * angle, w[2] * angle]);
                    } else {
                        r = mat_mul(&r, &axis_angle(axis, angle));
                        // Turning about an anchor off the body origin moves the origin too.
                        let c = mat_vec(&r, anchor);
                        p = [x[0] - c[0], x[1] - c[1], x[2] - c[2]];
                    }
                    joint(index, slide, w, x);
                }
            }
        }
        (add(p, mat_vec(&r, self.site_pos)), mat_mul(&r, &self.site_rot))
    }
}

const IDENTITY: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// Row-major rotation of a quaternion `[w, x, y, z]`, normalised first (MuJoCo stores unit ones).
fn mat_from_quat(q: [f64; 4]) -> [f64; 9] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    crate::rotation::mat_from_quat([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
}

/// Rodrigues: the rotation by `angle` about the unit `axis`.
fn axis_angle(a: [f64; 3], angle: f64) -> [f64; 9] {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        c + t * a[0] * a[0],
        t * a[0] * a[1] - s * a[2],
        t * a[0] * a[2] + s * a[1],
        t * a[0] * a[1] + s * a[2],
        c + t * a[1] * a[1],
        t * a[1] * a[2] - s * a[0],
        t * a[0] * a[2] - s * a[1],
        t * a[1] * a[2] + s * a[0],
        c + t * a[2] * a[2],
    ]
}

fn mat_mul(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
    let mut c = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
        }
    }
    c
}

fn mat_vec(a: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        a[0] * v[0] + a[1] * v[1] + a[2] * v[2],
        a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
        a[6] * v[0] + a[7] * v[1] + a[8] * v[2],
    ]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
