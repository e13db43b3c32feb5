//! Helpers shared by the sim tests.
#![allow(dead_code)]

use causarm_sim::{Command, IkOptions, IkTarget, JointTarget, MagnetSwitch, Observation, Scene};

/// Moves the effector along a straight line to `goal` in `steps` environment steps, the z axis of
/// the effector held on `z_axis`, with the magnet switch applied on the first step.
pub fn move_line(
    scene: &mut Scene,
    goal: [f64; 3],
    z_axis: Option<[f64; 3]>,
    steps: usize,
    magnet: MagnetSwitch,
) -> Observation {
    let start = scene.observe().effector_position_m;
    let mut q = scene.joints();
    let opts = IkOptions { locked: vec![6], ..IkOptions::default() };
    let mut last = scene.observe();
    for k in 1..=steps {
        let s = k as f64 / steps as f64;
        let p = [0, 1, 2].map(|i| start[i] + s * (goal[i] - start[i]));
        q = scene.solve_ik(&q, &IkTarget { position_m: p, z_axis }, &opts).joints;
        let sw = if k == 1 { magnet } else { MagnetSwitch::Keep };
        last = scene.step(&Command { joints: JointTarget::Absolute(&q), magnet: sw }).unwrap().observation;
    }
    last
}

/// Holds the current targets for `steps` steps.
pub fn hold(scene: &mut Scene, steps: usize, magnet: MagnetSwitch) -> Observation {
    let zero = vec![0.0; scene.joints().len()];
    let mut last = scene.observe();
    for k in 0..steps {
        let sw = if k == 0 { magnet } else { MagnetSwitch::Keep };
        last = scene.step(&Command { joints: JointTarget::Delta(&zero), magnet: sw }).unwrap().observation;
    }
    last
}

/// A small deterministic generator for test configurations (no dependency needed).
pub struct Lcg(pub u64);
impl Lcg {
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}
