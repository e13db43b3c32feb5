//! The `Track` mapping: each step tried on a snapshot of the true simulator, its command
//! corrected by Newton steps on a finite-difference Jacobian until the achieved joint change is
//! the wanted one (the upper bound that a robot, which cannot look ahead, does not reach).

use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SimError, StepOutcome};

/// Joint perturbation of the finite-difference Jacobian (rad): MuJoCo is deterministic, so a
/// small one is clean, and it stays well inside the servos' linear range.
const JACOBIAN_STEP_RAD: f64 = 1e-4;

/// Achieved changes within this of the wanted ones (rad) end the search.
const TRACK_TOLERANCE_RAD: f64 = 1e-9;

/// The step whose achieved joint change is closest to `wanted` (see [`CommandMapping::Track`]).
pub(crate) fn track(
    scene: &mut Scene,
    wanted: &[f64],
    magnet: MagnetSwitch,
    newton_steps: usize,
) -> Result<StepOutcome, SimError> {
    let n = wanted.len();
    let saved = scene.snapshot();
    let miss = |achieved: &[f64]| -> Vec<f64> { wanted.iter().zip(achieved).map(|(w, a)| w - a).collect() };
    let worst = |m: &[f64]| m.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    let try_step = |scene: &mut Scene, command: &[f64], first: bool| -> Result<StepOutcome, SimError> {
        if !first {
            scene.restore(&saved)?;
        }
        scene.step(&Command { joints: JointTarget::Delta(command), magnet })
    };
    // The plain step first: it is often good enough (a joint at rest asked to stay).
    let mut command = wanted.to_vec();
    let first = try_step(scene, &command, true)?;
    let mut r = first.achieved.clone();
    let mut best = (worst(&miss(&r)), command.clone());
    let mut last = Some(first);
    if best.0 < TRACK_TOLERANCE_RAD {
        return Ok(last.expect("just stepped"));
    }
    // d achieved / d command by forward differences, column by column.
    let mut jac = vec![0.0; n * n];
    for j in 0..n {
        let mut c = command.clone();
        c[j] += JACOBIAN_STEP_RAD;
        let Ok(step) = try_step(scene, &c, false) else { break };
        for i in 0..n {
            jac[i * n + j] = (step.achieved[i] - r[i]) / JACOBIAN_STEP_RAD;
        }
    }
    last = None;
    for _ in 0..newton_steps {
        let correction = ridge_solve(&jac, &miss(&r), n);
        command = command.iter().zip(&correction).map(|(c, d)| c + d).collect();
        let Ok(step) = try_step(scene, &command, false) else { break };
        // Broyden's update: the Jacobian made true along the step just taken (the servos
        // saturate, so the response is far from affine over a large correction).
        let dr: Vec<f64> = step.achieved.iter().zip(&r).map(|(x, y)| x - y).collect();
        let dd: f64 = correction.iter().map(|x| x * x).sum();
        if dd > 1e-30 {
            for i in 0..n {
                let jd: f64 = (0..n).map(|k| jac[i * n + k] * correction[k]).sum();
                for k in 0..n {
                    jac[i * n + k] += (dr[i] - jd) * correction[k] / dd;
                }
            }
        }
        r = step.achieved.clone();
        let err = worst(&miss(&r));
        if err < best.0 {
            best = (err, command.clone());
            last = Some(step);
        } else {
            last = None;
        }
        if err < TRACK_TOLERANCE_RAD {
            break;
        }
    }
    if let Some(step) = last {
        // The best try was the last one simulated: the scene is already where it leads.
        return Ok(step);
    }
    try_step(scene, &best.1, false)
}

/// `x` minimising `|J x - b|^2 + 1e-10 |x|^2` (the normal equations, by Gaussian elimination
/// with partial pivoting): the Newton correction, defined even when a joint at its limit makes
/// `J` singular (that joint is then left alone).
fn ridge_solve(jac: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut a = vec![0.0; n * (n + 1)];
    for i in 0..n {
        for j in 0..n {
            a[i * (n + 1) + j] =
                (0..n).map(|k| jac[k * n + i] * jac[k * n + j]).sum::<f64>() + if i == j { 1e-10 } else { 0.0 };
        }
        a[i * (n + 1) + n] = (0..n).map(|k| jac[k * n + i] * b[k]).sum();
    }
    let w = n + 1;
    for col in 0..n {
        let pivot = (col..n).max_by(|&x, &y| a[x * w + col].abs().total_cmp(&a[y * w + col].abs())).expect("rows left");
        if pivot != col {
            for k in 0..w {
                a.swap(col * w + k, pivot * w + k);
            }
        }
        let p = a[col * w + col];
        for row in col + 1..n {
            let f = a[row * w + col] / p;
            for k in col..w {
                a[row * w + k] -= f * a[col * w + k];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row * w + k] * x[k]).sum();
        x[row] = (a[row * w + n] - s) / a[row * w + row];
    }
    x
}
