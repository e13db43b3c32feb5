//! Success rates of the scripted routine's own plans executed with the exact (oracle) actions,
//! open and closed loop, under each command mapping: the executor's ceiling before any model.
//!
//! `cargo run --release -p causarm-plan --example oracle_rates -- [episodes] [run_seed] [first] [stride] [f32] [fit]`
//! (default 50 episodes, seed 0, episode indices `first, first + stride, ...` from 0 by 1;
//! experiment 3's quick test split is episodes `800..1000` of seed 0; a nonzero `f32` rounds
//! the recorded states to `f32` first, as the datasets store them). The learned command model
//! is fitted on `fit` episodes (default 200) of indices from 1,000,000 up, which no executed
//! episode shares. Each row says whether its mapping looks ahead in the simulator (restores).

use causarm_datagen::{PickAndPlace, Routine, run_episode};
use causarm_plan::*;
use causarm_sim::Scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse()).collect::<Result<_, _>>()?;
    let episodes = args.first().copied().unwrap_or(50);
    let run_seed = args.get(1).copied().unwrap_or(0);
    let first = args.get(2).copied().unwrap_or(0);
    let stride = args.get(3).copied().unwrap_or(1).max(1);
    // Nonzero: the recorded states rounded to f32, as the experiments' datasets store them.
    let as_f32 = args.get(4).copied().unwrap_or(0) != 0;
    let fit_episodes = args.get(5).copied().unwrap_or(200);
    let routine = PickAndPlace::default();
    routine.validate()?;
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config())?;
    let oracle = OracleActions::new(layout.clone())?;
    const CLOSED: Mode = Mode::ClosedLoop { replan_every: None };
    let track = |newton_steps| CommandMapping::Track { newton_steps };
    let scaled = |gain| CommandMapping::Scaled { gain };
    let variants = [
        ("open loop, learned", Mode::OpenLoop, CommandMapping::Learned),
        ("closed loop, learned", CLOSED, CommandMapping::Learned),
        ("open loop, delta", Mode::OpenLoop, CommandMapping::Delta),
        ("open loop, scaled 2", Mode::OpenLoop, scaled(2.0)),
        ("open loop, track 2", Mode::OpenLoop, track(2)),
        ("open loop, track 4", Mode::OpenLoop, track(4)),
        ("open loop, track 6", Mode::OpenLoop, track(6)),
        ("closed loop, delta", CLOSED, CommandMapping::Delta),
        ("closed loop, scaled 1.5", CLOSED, scaled(1.5)),
        ("closed loop, scaled 2", CLOSED, scaled(2.0)),
        ("closed loop, scaled 3", CLOSED, scaled(3.0)),
        ("closed loop, track 2", CLOSED, track(2)),
        ("closed loop, track 6", CLOSED, track(6)),
        ("replan every 5, track 6", Mode::ClosedLoop { replan_every: Some(5) }, track(6)),
    ];
    let mut routine_ok = 0;
    let mut recorded = 0;
    let mut wins = vec![0usize; variants.len()];
    let mut errors = vec![Vec::new(); variants.len()];
    let mut seconds = vec![0.0; variants.len()];
    let mut misses = vec![Vec::new(); variants.len()];
    let mut looked_ahead = vec![0u64; variants.len()];
    let started = std::time::Instant::now();
    let mut planners = Vec::new();
    for index in (0..episodes).map(|k| first + k * stride) {
        let Ok(rec) = run_episode(&routine, &mut scene, index, run_seed) else { continue };
        recorded += 1;
        routine_ok += rec.stats.place_successes as usize;
        let mut states = rec.episode.states.clone();
        if as_f32 {
            states.iter_mut().for_each(|v| *v = f64::from(*v as f32));
        }
        planners.push((index, RecordedPlanner::new(layout.clone(), states)?));
    }
    let fit_runs: Vec<_> =
        (0..fit_episodes).filter_map(|k| run_episode(&routine, &mut scene, 1_000_000 + k, run_seed).ok()).collect();
    let commands = CommandModel::fit(
        &layout,
        fit_runs.iter().map(|r| CommandEpisode {
            states: &r.episode.states,
            actions: &r.episode.actions,
            commands: &r.episode.commands,
        }),
    )?;
    println!("command model: {:?}", commands.fit_report());
    // Each variant over every episode in turn on one scene and one executor, as experiment 3
    // runs them.
    for (v, (_, mode, mapping)) in variants.iter().enumerate() {
        let config = ExecConfig { mode: *mode, mapping: *mapping, ..ExecConfig::default() };
        let exec = Executor::with_command_model(layout.clone(), config, commands.clone())?;
        let restores = scene.restores();
        for (index, planner) in &planners {
            let t = std::time::Instant::now();
            let out = exec.execute(&mut scene, Start::episode(run_seed, *index), planner.goal(), planner, &oracle)?;
            wins[v] += usize::from(out.success);
            if !out.success {
                misses[v].push(*index);
            }
            errors[v].push(out.judgement.cube_error_m);
            seconds[v] += t.elapsed().as_secs_f64();
        }
        looked_ahead[v] = scene.restores() - restores;
    }
    println!(
        "{recorded} episodes recorded (seed {run_seed}); the routine's own success: {routine_ok}/{recorded}; {:.1} s",
        started.elapsed().as_secs_f64()
    );
    for (v, (name, _, _)) in variants.iter().enumerate() {
        let mut e = errors[v].clone();
        e.sort_by(f64::total_cmp);
        let median = e.get(e.len() / 2).copied().unwrap_or(f64::NAN);
        let max = e.last().copied().unwrap_or(f64::NAN);
        println!(
            "{name:<26} success {:>3}/{recorded}  cube error median {median:.4} m, max {max:.4} m, {:.1} ms per episode, \
             {} restores",
            wins[v],
            1e3 * seconds[v] / recorded.max(1) as f64,
            looked_ahead[v]
        );
        println!("{:<26} missed episodes {:?}", "", misses[v]);
    }
    Ok(())
}
