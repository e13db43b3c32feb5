//! `cargo xtask bench sim`: environment steps/s of the sim crate beside a bare `mj_step` loop of
//! the same scene, measured in the same run; the ratio is the share of physics time in a step.

use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneConfig};
use mujoco_rs::prelude::*;
use std::hint::black_box;
use std::time::Instant;

fn targets(scene: &Scene, n: usize, spread_rad: f64) -> Vec<Vec<f64>> {
    // Babbling-like commands: a new random target every step, within `spread_rad` of the start
    // pose (the whole range for the Panda's motor babbling; near the home pose for the iiwa, whose
    // flailing would otherwise sweep the cubes off the table and end the episode).
    let mut s = 0x9E3779B97F4A7C15u64;
    let mut uniform = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let limits = scene.joint_limits().to_vec();
    let home = scene.config().start_joints();
    (0..n)
        .map(|_| {
            limits
                .iter()
                .zip(&home)
                .map(|(r, h)| {
                    let (lo, hi) = ((h - spread_rad).max(r[0]), (h + spread_rad).min(r[1]));
                    lo + (hi - lo) * uniform()
                })
                .collect()
        })
        .collect()
}

fn bench(name: &str, config: SceneConfig, steps: usize, spread_rad: f64) {
    let substeps = config.substeps as usize;
    let mut scene = Scene::new(config).unwrap();
    let cmds = targets(&scene, steps, spread_rad);

    // The bare loop: the same compiled model, ctrl written directly, mj_step only.
    // It starts from the scene's reset state, so both loops simulate the same motion.
    scene.reset(1).unwrap();
    let model = Box::new(scene.model().clone());
    let mut data = MjData::new(model);
    let nu = data.model().ffi().nu as usize;
    let n_arm = cmds[0].len().min(nu);
    let (mut bare_s, mut scene_s) = (f64::INFINITY, f64::INFINITY);
    let mut dropped = 0;
    // Best of three, alternating, so a busy machine hurts both sides alike.
    for _ in 0..3 {
        scene.reset(1).unwrap();
        data.reset();
        data.qpos_mut().copy_from_slice(scene.qpos());
        let t = Instant::now();
        for q in &cmds {
            data.ctrl_mut()[..n_arm].copy_from_slice(&q[..n_arm]);
            if nu > n_arm {
                // The Panda's second finger servo follows the gripper target, as in the scene.
                data.ctrl_mut()[n_arm] = q[n_arm - 1];
            }
            for _ in 0..substeps {
                data.step();
            }
        }
        black_box(data.qpos()[0]);
        bare_s = bare_s.min(t.elapsed().as_secs_f64());

        let t = Instant::now();
        for q in &cmds {
            match scene.step(&Command { joints: JointTarget::Absolute(q), magnet: MagnetSwitch::Keep }) {
                Ok(out) => {
                    black_box(&out);
                }
                Err(e) => {
                    dropped += 1;
                    eprintln!("  {name}: {e}; reset");
                    scene.reset(dropped).unwrap();
                }
            }
        }
        scene_s = scene_s.min(t.elapsed().as_secs_f64());
    }

    let bare_rate = steps as f64 / bare_s;
    let scene_rate = steps as f64 / scene_s;
    println!(
        "{name:<16} scene {scene_rate:>9.0} env steps/s | bare mj_step {bare_rate:>9.0} env steps/s ({:>8.0} physics steps/s) | ratio {:.3}{}",
        bare_rate * substeps as f64,
        scene_rate / bare_rate,
        if dropped > 0 { format!(" ({dropped} unstable resets)") } else { String::new() }
    );
}

fn main() {
    let steps: usize = std::env::var("CAUSARM_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(20_000);
    println!("sim benchmark: {steps} environment steps, 10 substeps of 1/240 s, one thread; goal ratio >= 0.8");
    bench("panda", SceneConfig::panda(), steps, 10.0);
    bench("iiwa", SceneConfig::iiwa(0), steps, 0.4);
    bench("iiwa + 1 cube", SceneConfig::iiwa(1), steps, 0.4);
    bench("iiwa + 2 cubes", SceneConfig::iiwa(2), steps, 0.4);
}
