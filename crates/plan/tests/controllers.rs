//! Controllers in the scene: commands sent as they are, and every state a controller acted in
//! handed to the expert beside it.

use causarm_datagen::{PickAndPlace, Routine, run_episode};
use causarm_layout::Layout;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::PolicyOutput;
use causarm_plan::{CommandMapping, Controller, ExecConfig, Executor, Goal, ResolvedGoal, Result, Start};
use causarm_sim::Scene;
use std::cell::Cell;

/// Replays recorded rows (commands in the joints' place, the recorded magnet switch), one per
/// call, whatever the state.
struct Replay {
    layout: Layout,
    rows: Vec<Vec<f64>>,
    next: Cell<usize>,
}

impl Controller for Replay {
    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn act(&self, _state: &[f64], _goal: &ResolvedGoal) -> Result<Vec<f64>> {
        let t = self.next.get();
        self.next.set(t + 1);
        Ok(self.rows[t.min(self.rows.len() - 1)].clone())
    }

    fn output(&self) -> PolicyOutput {
        PolicyOutput::Commands
    }
}

#[test]
fn a_command_controller_has_its_commands_sent_as_they_are_and_each_acted_state_labelled() {
    let routine = PickAndPlace::default();
    let layout = routine.layout();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let joints = layout.require_action(JOINTS).unwrap().1;
    let magnet = layout.action_range(MAGNET).unwrap().start;
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    // The learned mapping would need a command model; a command controller does not use it.
    let config = ExecConfig { mapping: CommandMapping::Scaled { gain: 3.0 }, ..ExecConfig::default() };
    let exec = Executor::new(layout.clone(), config).unwrap();
    for index in [3, 4] {
        let recorded = run_episode(&routine, &mut scene, index, 0).unwrap().episode;
        let steps = recorded.actions.len() / ad;
        let rows = (0..steps)
            .map(|t| {
                let mut row = recorded.actions[t * ad..(t + 1) * ad].to_vec();
                row[joints.clone()].copy_from_slice(&recorded.commands[t * joints.len()..(t + 1) * joints.len()]);
                row
            })
            .collect();
        let replay = Replay { layout: layout.clone(), rows, next: Cell::new(0) };
        let states = &recorded.states;
        let goal = Goal::from_states(&layout, &states[..sd], &states[steps * sd..], routine.scene.cube_size_m).unwrap();
        let (out, labelled) = exec
            .execute_controller_labelled(&mut scene, Start::episode(0, index), &goal, &replay, &mut |s, g| {
                Ok(s.observe().state(&layout).unwrap().into_iter().chain(g.position_m).collect())
            })
            .unwrap();
        // The run stops at the release; up to there it is the recorded episode (to rounding:
        // theta + (target - theta) need not be the target's last bit).
        let release = (0..steps).find(|&t| recorded.actions[t * ad + magnet] < 0.0).unwrap();
        assert_eq!(out.steps, release + 1, "episode {index}");
        let n = (release + 2) * sd;
        let worst = out.executed[..n].iter().zip(&states[..n]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-9, "episode {index}: executed {worst} from the recorded states");
        assert!(out.success, "episode {index}: {:?}", out.judgement);
        // One label per action, asked in the state the controller acted in.
        assert_eq!(labelled.len(), out.steps);
        for (t, l) in labelled.iter().enumerate() {
            assert_eq!(l.state, out.executed[t * sd..(t + 1) * sd], "episode {index}, step {t}");
            assert_eq!(l.label[..sd], l.state[..]);
            assert_eq!(l.label[sd..], l.goal.position_m);
        }
    }
}

/// Sends the magnet, through the executor's inverse kinematics, to the waypoints a recorded
/// run sent it to: the displacement from the observed effector, one waypoint per call.
struct EffectorReplay {
    layout: Layout,
    waypoints: Vec<[f64; 3]>,
    magnet: Vec<f64>,
    next: Cell<usize>,
}

impl Controller for EffectorReplay {
    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn act(&self, state: &[f64], _goal: &ResolvedGoal) -> Result<Vec<f64>> {
        let t = self.next.get().min(self.waypoints.len() - 1);
        self.next.set(t + 1);
        let ef = &state[self.layout.state_range(causarm_layout::groups::EFFECTOR_POSITION).unwrap()];
        Ok((0..3).map(|i| self.waypoints[t][i] - ef[i]).chain([self.magnet[t]]).collect())
    }

    fn output(&self) -> PolicyOutput {
        PolicyOutput::Effector
    }
}

#[test]
fn an_effector_controller_moves_the_magnet_by_the_routines_inverse_kinematics() {
    let routine = PickAndPlace::default();
    let layout = routine.layout();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let magnet = layout.action_range(MAGNET).unwrap().start;
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let config = ExecConfig { mapping: CommandMapping::Scaled { gain: 3.0 }, ..ExecConfig::default() };
    let exec = Executor::new(layout.clone(), config).unwrap();
    for index in [5, 6] {
        let mut waypoints = Vec::new();
        let recorded = causarm_datagen::replay_episode(&routine, &mut scene, index, 0, &mut |_, _, a| {
            waypoints.push(a.waypoint_m.expect("the routine notes its waypoints"));
            true
        })
        .unwrap()
        .episode;
        let steps = recorded.actions.len() / ad;
        let magnets = (0..steps).map(|t| recorded.actions[t * ad + magnet]).collect();
        let replay = EffectorReplay { layout: layout.clone(), waypoints, magnet: magnets, next: Cell::new(0) };
        let states = &recorded.states;
        let goal = Goal::from_states(&layout, &states[..sd], &states[steps * sd..], routine.scene.cube_size_m).unwrap();
        assert_eq!(exec.mapping_name_for(&replay), "ik");
        let restores = scene.restores();
        let out = exec.execute_controller(&mut scene, Start::episode(0, index), &goal, &replay).unwrap();
        assert_eq!(scene.restores(), restores, "inverse kinematics never looks ahead");
        let n = (out.steps + 1) * sd;
        let worst = out.executed[..n].iter().zip(&states[..n]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-9, "episode {index}: executed {worst} from the recorded states");
        assert!(out.success, "episode {index}: {:?}", out.judgement);
    }
}
