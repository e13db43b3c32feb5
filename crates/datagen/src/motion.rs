//! Cartesian motion of the magnet through damped-least-squares IK, shared by the magnet routines.

use causarm_sim::{IkOptions, IkTarget, Scene};

/// The magnet faces straight down while it approaches, carries and places cubes.
pub(crate) const DOWN: [f64; 3] = [0.0, 0.0, -1.0];

/// Joint targets that move the effector from `from` toward `goal` by at most `speed_m`, the
/// magnet facing down, joint 7 (theta_6) held where it is (0 in these routines).
pub(crate) fn toward(scene: &Scene, joints: &[f64], from: [f64; 3], goal: [f64; 3], speed_m: f64) -> Vec<f64> {
    reach(scene, joints, waypoint(from, goal, speed_m))
}

/// The point at most `speed_m` from `from` on the way to `goal`.
pub(crate) fn waypoint(from: [f64; 3], goal: [f64; 3], speed_m: f64) -> [f64; 3] {
    let d = [goal[0] - from[0], goal[1] - from[1], goal[2] - from[2]];
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let s = if len > speed_m { speed_m / len } else { 1.0 };
    [from[0] + s * d[0], from[1] + s * d[1], from[2] + s * d[2]]
}

/// Joint targets that put the effector at `position_m`, the magnet facing down (the inverse
/// kinematics every magnet routine moves by, from the scene's kinematic model alone: it never
/// steps the scene). The solve starts
/// from the current configuration; when that gets stuck (at a joint limit, after wild babbling),
/// it starts again from the home pose turned toward the target, and the better answer wins.
/// Iteration limits: 30 for the local solve (3-5 used typically), 20 for the fresh one (those that
/// converge take 2-6, rarely up to 17; those that do not are waypoints the magnet cannot reach
/// facing down, which the tilted solve then handles).
pub fn reach(scene: &Scene, joints: &[f64], position_m: [f64; 3]) -> Vec<f64> {
    let options = IkOptions { locked: vec![6], max_iterations: 30, ..IkOptions::default() };
    let target = IkTarget { position_m, z_axis: Some(DOWN) };
    let local = scene.solve_ik(joints, &target, &options);
    if local.converged {
        return local.joints;
    }
    let mut seed = scene.config().robot.home_joints();
    seed[0] = position_m[1].atan2(position_m[0]);
    let fresh = scene.solve_ik(&seed, &target, &IkOptions { max_iterations: 20, ..options.clone() });
    let cost = |s: &causarm_sim::IkSolution| s.position_error_m + 0.1 * s.axis_error_rad;
    let best = if cost(&fresh) < cost(&local) { fresh } else { local };
    if best.position_error_m < 0.005 {
        return best.joints;
    }
    // Close to the base the magnet cannot face straight down: let it tilt rather than miss.
    let tilted = scene.solve_ik(&best.joints, &IkTarget { z_axis: None, ..target }, &options);
    if tilted.position_error_m < best.position_error_m { tilted.joints } else { best.joints }
}

pub(crate) fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

pub(crate) fn horizontal_distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}
