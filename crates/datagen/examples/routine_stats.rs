//! Runs a few episodes of each routine in memory and prints their counts: a quick look at how
//! well the routines pick and place. `cargo run --release -p causarm-datagen --example routine_stats`
use causarm_datagen::{EpisodeStats, MagnetPlay, PickAndPlace, Routine, run_episode};
use causarm_sim::Scene;

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let routines: Vec<Box<dyn Routine>> = vec![Box::new(MagnetPlay::default()), Box::new(PickAndPlace::default())];
    for routine in routines {
        let mut scene = Scene::new(routine.scene_config()).unwrap();
        let mut total = EpisodeStats::default();
        let (mut steps, mut dropped) = (0, 0);
        for i in 0..n {
            match run_episode(routine.as_ref(), &mut scene, i, 1) {
                Ok(r) => {
                    steps += r.episode.actions.len() / routine.layout().action_dim();
                    total += r.stats;
                }
                Err(e) => {
                    dropped += 1;
                    eprintln!("episode {i}: {e}");
                }
            }
        }
        println!("{}: {n} episodes, {steps} steps, {dropped} dropped, {total:?}", routine.name());
    }
}
