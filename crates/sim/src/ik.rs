//! Damped-least-squares inverse kinematics of the effector point, on the scene's own model.

use crate::Scene;
use faer::Mat;
use faer::linalg::solvers::Solve;

/// What the effector should do.
#[derive(Debug, Clone, PartialEq)]
pub struct IkTarget {
    /// Target position of the effector point (m, world frame).
    pub position_m: [f64; 3],
    /// Optional target direction of the effector frame's z axis (a unit vector, world frame),
    /// e.g. `[0, 0, -1]` for a magnet facing down. Rotation about that axis is left free.
    pub z_axis: Option<[f64; 3]>,
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Damping lambda of (J J^T + lambda^2 I).
    pub damping: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when the position error is below this (m) and the axis error below `tolerance_rad`.
    pub tolerance_m: f64,
    /// Axis tolerance (rad).
    pub tolerance_rad: f64,
    /// Largest joint change per iteration (rad), for a well-behaved path.
    pub max_step_rad: f64,
    /// Joints that must not move (indices into `joints`), e.g. the iiwa's joint 7 held at 0.
    pub locked: Vec<usize>,
    /// Weight of the orientation rows relative to the position rows (m per rad).
    pub orientation_weight: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            damping: 0.05,
            max_iterations: 100,
            tolerance_m: 1e-4,
            tolerance_rad: 1e-3,
            max_step_rad: 0.2,
            locked: Vec::new(),
            orientation_weight: 0.3,
        }
    }
}

/// The result of a solve.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// The configuration found (within joint limits).
    pub joints: Vec<f64>,
    /// Remaining position error (m).
    pub position_error_m: f64,
    /// Remaining angle between the effector z axis and the target one (rad; 0 without one).
    pub axis_error_rad: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether both tolerances were met.
    pub converged: bool,
}

impl Scene {
    /// Solves for a configuration that puts the effector at `target`, starting from `start`.
    /// Entries of `start` past the arm's joints (the Panda's gripper) are kept.
    pub fn solve_ik(&mut self, start: &[f64], target: &IkTarget, options: &IkOptions) -> IkSolution {
        let mut q = self.clip(start);
        let n = q.len();
        let mut iterations = 0;
        loop {
            let (pos, rot) = self.effector_pose(&q);
            let ep = [target.position_m[0] - pos[0], target.position_m[1] - pos[1], target.position_m[2] - pos[2]];
            let pos_err = (ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]).sqrt();
            // Axis error: the rotation vector that turns the current z axis onto the target one.
            let (er, axis_err) = match target.z_axis {
                Some(zt) => {
                    let z = [rot[2], rot[5], rot[8]];
                    let c = cross(z, zt);
                    let s = norm(c);
                    let angle = s.atan2(dot(z, zt));
                    let scale = if s > 1e-12 { angle / s } else { 0.0 };
                    (Some([c[0] * scale, c[1] * scale, c[2] * scale]), angle)
                }
                None => (None, 0.0),
            };
            let converged = pos_err < options.tolerance_m && axis_err < options.tolerance_rad;
            if converged || iterations == options.max_iterations {
                return IkSolution {
                    joints: q,
                    position_error_m: pos_err,
                    axis_error_rad: axis_err,
                    iterations,
                    converged,
                };
            }
            iterations += 1;

            let (jp, jr) = self.effector_jacobian(&q);
            let rows = if er.is_some() { 6 } else { 3 };
            let w = options.orientation_weight;
            let free = |j: usize| j < 7 && !options.locked.contains(&j);
            let jac = Mat::<f64>::from_fn(rows, n, |r, c| {
                if !free(c) {
                    0.0
                } else if r < 3 {
                    jp[r * n + c]
                } else {
                    w * jr[(r - 3) * n + c]
                }
            });
            let err = Mat::<f64>::from_fn(rows, 1, |r, _| if r < 3 { ep[r] } else { w * er.expect("6 rows")[r - 3] });
            // dq = J^T (J J^T + lambda^2 I)^-1 e: a rows x rows solve, rows <= 6.
            let mut jjt = &jac * jac.transpose();
            for i in 0..rows {
                jjt[(i, i)] += options.damping * options.damping;
            }
            let y = jjt.llt(faer::Side::Lower).map(|llt| llt.solve(&err));
            let Ok(y) = y else {
                return IkSolution {
                    joints: q,
                    position_error_m: pos_err,
                    axis_error_rad: axis_err,
                    iterations,
                    converged,
                };
            };
            let dq = jac.transpose() * &y;
            let largest = (0..n).map(|i| dq[(i, 0)].abs()).fold(0.0, f64::max);
            let scale = if largest > options.max_step_rad { options.max_step_rad / largest } else { 1.0 };
            let next: Vec<f64> = (0..n).map(|i| q[i] + scale * dq[(i, 0)]).collect();
            q = self.clip(&next);
        }
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
