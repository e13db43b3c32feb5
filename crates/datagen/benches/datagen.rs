//! `cargo xtask bench datagen`: steps/s of each routine on 1 and 2 threads, beside a bare
//! `mj_step` loop of the same scene on one thread in the same run, replaying the servo targets the
//! routine commanded (the same motion, without the routine, IK, observation and recording), and
//! the ratio (each rate the best of 3 interleaved rounds, 1 with `CAUSARM_BENCH_QUICK`); then the
//! wall time of experiment 1's 500,000 babbling steps (a temporary dataset).

use causarm_datagen::{MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig, ScenePool, generate, run_episode};
use causarm_sim::Scene;
use mujoco_rs::prelude::*;
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Instant;

/// The servo targets a routine commanded in `episodes` episodes (seed 7), per episode, for the
/// bare loop to replay.
fn record_targets(routine: &dyn Routine, episodes: u64) -> Vec<(u64, Vec<Vec<f64>>)> {
    let layout = routine.layout();
    let (sd, cd) = (layout.state_dim(), layout.command_dim());
    let joints = layout.state_range("joints").unwrap();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let mut runs = Vec::new();
    for i in 0..episodes {
        let Ok(rec) = run_episode(routine, &mut scene, i, 7) else { continue };
        let ep = rec.episode;
        let steps = ep.commands.len() / cd;
        let targets: Vec<Vec<f64>> = (0..steps)
            .map(|t| (0..cd).map(|k| ep.states[t * sd + joints.start + k] + ep.commands[t * cd + k]).collect())
            .collect();
        runs.push((i, targets));
    }
    runs
}

/// Environment steps/s of a bare mj_step loop on the routine's scene, replaying the servo targets
/// the routine commanded (`runs`, from [`record_targets`]), so both sides simulate the same
/// motion, one thread.
fn bare_rate(routine: &dyn Routine, runs: &[(u64, Vec<Vec<f64>>)]) -> f64 {
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let substeps = routine.scene_config().substeps;
    let mut data = MjData::new(Box::new(scene.model().clone()));
    let nu = data.model().ffi().nu as usize;
    let mut total = 0usize;
    let mut elapsed = 0.0;
    for (i, targets) in runs {
        // Start from the episode's own reset state (the scene's qpos after reset).
        scene.reset(causarm_datagen::episode_seed(7, *i)).unwrap();
        data.reset();
        data.qpos_mut().copy_from_slice(scene.qpos());
        let t = Instant::now();
        for q in targets {
            let n = q.len().min(nu);
            data.ctrl_mut()[..n].copy_from_slice(&q[..n]);
            if nu > n {
                data.ctrl_mut()[n] = q[n - 1];
            }
            for _ in 0..substeps {
                data.step();
            }
        }
        black_box(data.qpos()[0]);
        elapsed += t.elapsed().as_secs_f64();
        total += targets.len();
    }
    total as f64 / elapsed
}

/// Environment steps/s of a routine's episodes, on a pool of `threads`.
fn routine_rate(routine: &dyn Routine, episodes: u64, threads: usize) -> f64 {
    let threads_pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    // Scenes are built before the clock starts, as a long run amortises them.
    let scenes = ScenePool::new(routine.scene_config()).unwrap();
    // Every worker holds a scene at once (the barrier), so the pool has one per thread.
    let barrier = std::sync::Barrier::new(threads);
    threads_pool.broadcast(|_| scenes.with(|_| barrier.wait()));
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
    // The machine's speed drifts by 10-20% from second to second (a fixed mj_step loop alone
    // shows it), so each rate is the best of `rounds` rounds, taken bare, 1 thread, 2 threads in turn.
    let rounds = if quick { 1 } else { 3 };
    for (routine, episodes) in &routines {
        let runs = record_targets(routine.as_ref(), *episodes);
        let (mut bare, mut one, mut two) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..rounds {
            bare = bare.max(bare_rate(routine.as_ref(), &runs));
            one = one.max(routine_rate(routine.as_ref(), *episodes, 1));
            two = two.max(routine_rate(routine.as_ref(), *episodes, 2));
        }
        println!(
            "{:<15} 1 thread {one:>8.0} steps/s | 2 threads {two:>8.0} steps/s | bare mj_step replay (1 thread) {bare:>8.0} env steps/s | ratio {:.2} / {:.2}",
            routine.name(),
            one / bare,
            two / bare
        );
    }
    println!("(each rate the best of {rounds} interleaved rounds)");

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
