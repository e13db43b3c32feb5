//! Fresh goals: drawn by the routine's rule, every kind of them, each a goal the scene can take,
//! and none a recorded episode's.

use causarm_datagen::{PickAndPlace, Routine, episode_seed};
use causarm_plan::{Goal, Target, sample_goal};
use causarm_sim::Scene;

#[test]
fn fresh_goals_cover_placements_and_both_stacking_orders_and_are_valid() {
    let routine = PickAndPlace::default();
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let (mut stacks, mut spots) = ([0usize; 2], 0usize);
    for k in 0..100u64 {
        let state = scene.reset(episode_seed(7, (1 << 40) + k)).unwrap().state(&layout).unwrap();
        let goal = sample_goal(k, &layout, &state, scene.config(), routine.stack_probability).unwrap();
        goal.check(&layout, &state, scene.config()).unwrap();
        assert_eq!(goal, sample_goal(k, &layout, &state, scene.config(), routine.stack_probability).unwrap());
        match goal.target {
            Target::On { cube } => {
                assert_ne!(cube, goal.cube);
                stacks[goal.cube] += 1;
            }
            Target::At { .. } => spots += 1,
        }
        // It parses back from its printed form.
        let again = Goal::parse(&goal.to_string(), 2).unwrap();
        assert_eq!(again.cube, goal.cube);
    }
    assert!(stacks[0] > 10 && stacks[1] > 10 && spots > 30, "stacks {stacks:?}, table spots {spots}");
}

#[test]
fn a_fresh_start_and_goal_is_no_recorded_episodes() {
    let routine = PickAndPlace::default();
    let layout = routine.layout();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let sd = layout.state_dim();
    let recorded: Vec<Vec<f64>> =
        (0..200).map(|i| scene.reset(episode_seed(0, i)).unwrap().state(&layout).unwrap()).collect();
    for k in 0..30u64 {
        let state = scene.reset(episode_seed(0, (1 << 40) + k)).unwrap().state(&layout).unwrap();
        assert_eq!(state.len(), sd);
        assert!(recorded.iter().all(|r| r != &state), "fresh start {k} is a recorded episode's start");
        let goal = sample_goal(k, &layout, &state, scene.config(), 0.5).unwrap();
        let goal_state = goal.goal_state(&layout, &state, scene.config().cube_size_m).unwrap();
        assert!(recorded.iter().all(|r| r != &goal_state));
    }
}
