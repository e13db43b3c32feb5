//! `cargo xtask bench datagen`: steps/s of each routine on 1 and 2 threads, beside a bare
//! `mj_step` loop of the same scene on one thread in the same run, and the ratio; then the wall time
//! of experiment 1's 500,000 babbling steps (written to a temporary dataset).

use causarm_datagen::{MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig, ScenePool, generate, run_episode};
use causarm_sim::Scene;
use mujoco_rs::prelude::*;
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Instant;

/// Physics steps/s of a bare mj_step loop on the routine's scene, ctrl held at the start pose.
fn bare_rate(routine: &dyn Routine, physics_steps: usize) -> f64 {
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    scene.reset(1).unwrap();
    let mut data = MjData::new(Box::new(scene.model().try_clone().unwrap()));
    let start = routine.scene_config().start_joints();
    let n = data.model().ffi().nu as usize;
    for (i, q) in start.iter().take(n).enumerate() {
        data.ctrl_mut()[i] = *q;
    }
    let t = Instant::now();
    for _ in 0..physics_steps {
        data.step();
    }
    black_box(data.qpos()[0]);
    physics_steps as f64 / t.elapsed().as_secs_f64()
}

/// Environment steps/s of a routine's episodes, on a pool of `threads`.
fn routine_rate(routine: &dyn Routine, episodes: u64, threads: usize) -> f64 {
    let threads_pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    // Scenes are built before the clock starts, as a long run amortises them.
    let scenes = ScenePool::new(routine.scene_config()).unwrap();
    threads_pool.broadcast(|_| scenes.with(|_| ()));
    let t = Instant::now();
    let steps: usize = threads_pool.install(|| {
        (0..episodes)
            .into_par_iter()
            .map(|i| {
                scenes.with(|scene| run_episode(routine, scene, i, 7).map(|r| r.episode.actions.len()).unwrap_or(0))
            })
            .sum()
    });
    let steps = steps / routine.layout().action_dim();
    steps as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let quick = std::env::var("CAUSARM_BENCH_QUICK").is_ok();
    println!("datagen benchmark (rayon threads available: {})", rayon::current_num_threads());
    let routines: Vec<(Box<dyn Routine>, u64)> = vec![
        (Box::new(MotorBabbling::default()), if quick { 4 } else { 20 }),
        (Box::new(MagnetPlay::default()), if quick { 4 } else { 20 }),
        (Box::new(PickAndPlace::default()), if quick { 40 } else { 400 }),
    ];
    for (routine, episodes) in &routines {
        let substeps = f64::from(routine.scene_config().substeps);
        let bare = bare_rate(routine.as_ref(), 200_000) / substeps;
        let one = routine_rate(routine.as_ref(), *episodes, 1);
        let two = routine_rate(routine.as_ref(), *episodes, 2);
        println!(
            "{:<15} 1 thread {one:>8.0} steps/s | 2 threads {two:>8.0} steps/s | bare mj_step (1 thread) {bare:>8.0} env steps/s | ratio {:.2} / {:.2}",
            routine.name(),
            one / bare,
            two / bare
        );
    }

    let dir = std::env::temp_dir().join(format!("causarm-bench-datagen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let steps: u64 = if quick { 20_000 } else { 500_000 };
    let routine = MotorBabbling::default();
    let run = RunConfig { episodes: steps / routine.steps_per_episode as u64, episodes_per_shard: 50, seed: 1 };
    let t = Instant::now();
    let summary = generate(&routine, &dir, &run, &|_| {}).unwrap();
    println!(
        "experiment 1 datagen: {} babbling steps written in {:.1} s on {} threads (goal: 500,000 in < 45 s on 2 cores)",
        summary.steps,
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
