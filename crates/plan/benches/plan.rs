//! Planning + execution of one pick-and-place episode (`cargo xtask bench plan`).
//!
//! One recorded episode of the default routine (run seed 0, episode 1: a placement of 33
//! steps) is planned and executed: with the recorded planner and the exact (oracle) actions,
//! open and closed loop, under each command mapping; and closed loop with an inverse model
//! (trained one epoch on that episode's own transitions: its accuracy is beside the point, its
//! cost per step is not) on the recorded plan and on the straight-line baseline. Each figure is
//! the best of five runs after a warm-up, beside the baseline measured in the same run: the
//! scripted routine recording the same episode (its IK per step, one simulation per step).

use causarm_datagen::{PickAndPlace, Routine, run_episode};
use causarm_dataset::{Matrix, Transitions};
use causarm_models::{ImConfig, ImKind, InverseModel, TrainConfig, default_device};
use causarm_plan::*;
use causarm_sim::Scene;
use std::time::Instant;

const RUN_SEED: u64 = 0;
const EPISODE: u64 = 1;

/// Seconds of the best of five runs of `f` after one warm-up.
fn best_of_five(mut f: impl FnMut()) -> f64 {
    f();
    (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// The episode's transitions, for a quick inverse model.
fn transitions(layout: &causarm_layout::Layout, states: &[f64], actions: &[f64]) -> Transitions {
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let n = actions.len() / ad;
    let m = |v: &[f64], cols| Matrix::new(n, cols, v.iter().map(|&x| x as f32).collect()).unwrap();
    Transitions {
        layout: layout.clone(),
        states: m(&states[..n * sd], sd),
        actions: m(actions, ad),
        next_states: m(&states[sd..], sd),
        episode: vec![EPISODE; n],
        step: (0..n as u32).collect(),
    }
}

fn main() {
    let routine = PickAndPlace::default();
    routine.validate().unwrap();
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let rec = run_episode(&routine, &mut scene, EPISODE, RUN_SEED).unwrap();
    let steps = rec.episode.actions.len() / layout.action_dim();
    let baseline = best_of_five(|| {
        run_episode(&routine, &mut scene, EPISODE, RUN_SEED).unwrap();
    });
    println!(
        "causarm-plan: planning + execution of one episode ({steps} steps, run seed {RUN_SEED}, episode {EPISODE})"
    );
    println!("{:<52} {:>9.2} ms  (baseline)", "scripted routine recording it (IK + 1 sim per step)", 1e3 * baseline);

    let planner = RecordedPlanner::new(layout.clone(), rec.episode.states.clone()).unwrap();
    let oracle = OracleActions::new(layout.clone()).unwrap();
    let goal = planner.goal().to_vec();
    let closed = Mode::ClosedLoop { replan_every: None };
    let mut row = |name: &str, mode: Mode, mapping: CommandMapping, planner: &dyn Planner, model: &dyn ActionModel| {
        let exec = Executor::new(layout.clone(), ExecConfig { mode, mapping, ..ExecConfig::default() }).unwrap();
        let mut success = false;
        let s = best_of_five(|| {
            let out = exec.execute(&mut scene, Start::episode(RUN_SEED, EPISODE), &goal, planner, model);
            success = out.unwrap().success;
        });
        println!("{name:<52} {:>9.2} ms  ({:.2}x the routine; success: {success})", 1e3 * s, s / baseline);
    };
    let track = CommandMapping::Track { newton_steps: 6 };
    row("recorded plan, oracle, open loop, track 6", Mode::OpenLoop, track, &planner, &oracle);
    row("recorded plan, oracle, closed loop, track 6", closed, track, &planner, &oracle);
    row(
        "recorded plan, oracle, closed loop, track 2",
        closed,
        CommandMapping::Track { newton_steps: 2 },
        &planner,
        &oracle,
    );
    row(
        "recorded plan, oracle, closed loop, scaled 2",
        closed,
        CommandMapping::Scaled { gain: 2.0 },
        &planner,
        &oracle,
    );
    row("recorded plan, oracle, closed loop, delta", closed, CommandMapping::Delta, &planner, &oracle);

    let data = transitions(&layout, &rec.episode.states, &rec.episode.actions);
    let train = TrainConfig { epochs: 1, ..TrainConfig::default() };
    let (im, _) =
        InverseModel::train(ImKind::Monolithic, &data, &ImConfig::default(), &train, &default_device(), &|_, _| {})
            .unwrap();
    row("recorded plan, IM (1 epoch), open loop, track 6", Mode::OpenLoop, track, &planner, &im);
    row("recorded plan, IM (1 epoch), closed loop, track 6", closed, track, &planner, &im);
    let line = StraightLine::new(layout.clone(), steps).unwrap();
    row("straight line, IM (1 epoch), closed loop, track 6", closed, track, &line, &im);
}
