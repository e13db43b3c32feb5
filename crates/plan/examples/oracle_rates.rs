//! Success rates of the scripted routine's own plans executed with the exact (oracle) actions,
//! open and closed loop, under each command mapping: the executor's ceiling before any model.
//!
//! `cargo run --release -p causarm-plan --example oracle_rates -- [episodes] [run_seed]`
//! (default 50 episodes, seed 0).

use causarm_datagen::{PickAndPlace, Routine, run_episode};
use causarm_plan::*;
use causarm_sim::Scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse()).collect::<Result<_, _>>()?;
    let episodes = args.first().copied().unwrap_or(50);
    let run_seed = args.get(1).copied().unwrap_or(0);
    let routine = PickAndPlace::default();
    routine.validate()?;
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config())?;
    let oracle = OracleActions::new(layout.clone())?;
    let variants = [
        ("open loop, delta", Mode::OpenLoop, CommandMapping::Delta),
        ("open loop, track 6", Mode::OpenLoop, CommandMapping::Track { newton_steps: 6 }),
        ("closed loop, delta", Mode::ClosedLoop { replan_every: None }, CommandMapping::Delta),
        ("closed loop, track 6", Mode::ClosedLoop { replan_every: None }, CommandMapping::Track { newton_steps: 6 }),
    ];
    let mut routine_ok = 0;
    let mut recorded = 0;
    let mut wins = vec![0usize; variants.len()];
    let mut errors = vec![Vec::new(); variants.len()];
    let started = std::time::Instant::now();
    for index in 0..episodes {
        let Ok(rec) = run_episode(&routine, &mut scene, index, run_seed) else { continue };
        recorded += 1;
        routine_ok += rec.stats.place_successes as usize;
        let planner = RecordedPlanner::new(layout.clone(), rec.episode.states.clone())?;
        for (v, (_, mode, mapping)) in variants.iter().enumerate() {
            let config = ExecConfig { mode: *mode, mapping: *mapping, ..ExecConfig::default() };
            let exec = Executor::new(layout.clone(), config)?;
            let out = exec.execute(&mut scene, Start::episode(run_seed, index), planner.goal(), &planner, &oracle)?;
            wins[v] += usize::from(out.success);
            errors[v].push(out.judgement.cube_error_m);
        }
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
        println!("{name:<24} success {}/{recorded}  cube error median {median:.4} m, max {max:.4} m", wins[v]);
    }
    Ok(())
}
