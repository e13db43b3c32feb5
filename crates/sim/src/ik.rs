//! Damped-least-squares inverse kinematics of the effector point, on the arm's closed-form
//! kinematics ([`Scene::chain`]).

use crate::Scene;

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

/// The most joints a solve handles (the Panda's 8 with its gripper).
const MAX_JOINTS: usize = 16;

impl Scene {
    /// Solves for a configuration that puts the effector at `target`, starting from `start`.
    /// Entries of `start` past the arm's joints (the Panda's gripper) are kept.
    ///
    /// Each iteration takes a damped-least-squares step dq = J^T (J J^T + lambda^2 I)^-1 e on the
    /// closed-form kinematics of [`Scene::chain`] (a 3 x 3 or 6 x 6 Cholesky solve, no MuJoCo call
    /// and no heap allocation), scaled so no joint moves more than `max_step_rad`, then clipped
    /// to the joint limits.
    pub fn solve_ik(&self, start: &[f64], target: &IkTarget, options: &IkOptions) -> IkSolution {
        let mut q = self.clip(start);
        let n = q.len();
        assert!(n <= MAX_JOINTS, "at most {MAX_JOINTS} joints");
        let limits = self.joint_limits();
        let chain = self.chain();
        let w = options.orientation_weight;
        let free: [bool; MAX_JOINTS] = std::array::from_fn(|j| j < n.min(7) && !options.locked.contains(&j));
        let mut columns = [[0.0; 6]; MAX_JOINTS];
        let mut iterations = 0;
        loop {
            let (pos, rot) = chain.pose_and_jacobian(&q, &mut columns[..n]);
            let ep = [target.position_m[0] - pos[0], target.position_m[1] - pos[1], target.position_m[2] - pos[2]];
            let pos_err = norm(ep);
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
            let done = |q: Vec<f64>, iterations| IkSolution {
                joints: q,
                position_error_m: pos_err,
                axis_error_rad: axis_err,
                iterations,
                converged,
            };
            if converged || iterations == options.max_iterations {
                return done(q, iterations);
            }
            iterations += 1;

            // The step on the weighted rows: position, then (with a target axis) orientation.
            let mut dq = [0.0; MAX_JOINTS];
            let lambda2 = options.damping * options.damping;
            let solved = match er {
                Some(er) => {
                    let e = [ep[0], ep[1], ep[2], w * er[0], w * er[1], w * er[2]];
                    dls_step::<6>(&columns[..n], &free[..n], w, e, lambda2, &mut dq[..n])
                }
                None => dls_step::<3>(&columns[..n], &free[..n], w, ep, lambda2, &mut dq[..n]),
            };
            if !solved {
                return done(q, iterations);
            }
            let largest = dq[..n].iter().map(|d| d.abs()).fold(0.0, f64::max);
            let scale = if largest > options.max_step_rad { options.max_step_rad / largest } else { 1.0 };
            for k in 0..n {
                q[k] = (q[k] + scale * dq[k]).clamp(limits[k][0], limits[k][1]);
            }
        }
    }
}

/// The damped-least-squares step dq = J^T (J J^T + lambda2 I)^-1 e on the first `R` rows of the
/// Jacobian `columns` (rows 3.. weighted by `w`), free columns only; false when the R x R system is
/// not positive definite (lambda2 = 0 at a singularity).
fn dls_step<const R: usize>(
    columns: &[[f64; 6]],
    free: &[bool],
    w: f64,
    e: [f64; R],
    lambda2: f64,
    dq: &mut [f64],
) -> bool {
    let weighted = |col: &[f64; 6]| -> [f64; R] { std::array::from_fn(|r| if r < 3 { col[r] } else { w * col[r] }) };
    // A = J J^T + lambda2 I (lower triangle).
    let mut a = [[0.0; R]; R];
    for (col, _) in columns.iter().zip(free).filter(|(_, f)| **f) {
        let c = weighted(col);
        for i in 0..R {
            for j in 0..=i {
                a[i][j] += c[i] * c[j];
            }
        }
    }
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += lambda2;
    }
    let Some(y) = cholesky_solve(a, e) else { return false };
    for ((d, col), _) in dq.iter_mut().zip(columns).zip(free).filter(|(_, f)| **f) {
        let c = weighted(col);
        *d = (0..R).map(|r| c[r] * y[r]).sum();
    }
    true
}

/// Solves `A y = b` for a symmetric positive definite `A` given by its lower triangle (Cholesky);
/// `None` when a pivot is not positive.
fn cholesky_solve<const R: usize>(mut a: [[f64; R]; R], mut b: [f64; R]) -> Option<[f64; R]> {
    // A = L L^T, L over a's lower triangle; `inv` holds 1 / L_jj.
    let mut inv = [0.0; R];
    for j in 0..R {
        let d = a[j][j] - (0..j).map(|k| a[j][k] * a[j][k]).sum::<f64>();
        if !d.is_finite() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        a[j][j] = d;
        inv[j] = 1.0 / d;
        for i in j + 1..R {
            a[i][j] = (a[i][j] - (0..j).map(|k| a[i][k] * a[j][k]).sum::<f64>()) * inv[j];
        }
    }
    // L z = b, then L^T y = z.
    for i in 0..R {
        b[i] = (b[i] - (0..i).map(|k| a[i][k] * b[k]).sum::<f64>()) * inv[i];
    }
    for i in (0..R).rev() {
        b[i] = (b[i] - (i + 1..R).map(|k| a[k][i] * b[k]).sum::<f64>()) * inv[i];
    }
    Some(b)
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
