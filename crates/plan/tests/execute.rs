//! The executor checked before any model: the scripted routine's own recorded states, executed
//! with the exact (oracle) actions, reach the goal; bad input is a clear error; a bad plan is
//! judged a failure.

use causarm_datagen::{PickAndPlace, Recorded, Routine, run_episode};
use causarm_layout::Layout;
use causarm_layout::groups::{MAGNET, OBJECT1_POSITION};
use causarm_plan::*;
use causarm_sim::Scene;

const RUN_SEED: u64 = 0;

/// Episode `index` of the default pick-and-place run seeded [`RUN_SEED`], with a scene to run in,
/// its recorded planner and the oracle.
struct Fixture {
    scene: Scene,
    rec: Recorded,
    layout: Layout,
    planner: RecordedPlanner,
    oracle: OracleActions,
    start: Start<'static>,
}

fn fixture(index: u64) -> Fixture {
    let routine = PickAndPlace::default();
    routine.validate().unwrap();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let rec = run_episode(&routine, &mut scene, index, RUN_SEED).unwrap();
    assert_eq!(rec.stats.place_successes, 1, "the routine itself placed episode {index}'s cube");
    let layout = routine.layout();
    let planner = RecordedPlanner::new(layout.clone(), rec.episode.states.clone()).unwrap();
    let oracle = OracleActions::new(layout.clone()).unwrap();
    Fixture { scene, rec, layout, planner, oracle, start: Start::episode(RUN_SEED, index) }
}

impl Fixture {
    /// The recorded plan toward the recorded goal with the oracle.
    fn run(&mut self, mode: Mode, mapping: CommandMapping) -> Outcome {
        let exec = executor(&self.layout, mode, mapping);
        exec.execute(&mut self.scene, self.start, self.planner.goal(), &self.planner, &self.oracle).unwrap()
    }
}

fn executor(layout: &Layout, mode: Mode, mapping: CommandMapping) -> Executor {
    Executor::with_command_model(layout.clone(), ExecConfig { mode, mapping, ..ExecConfig::default() }, commands())
        .unwrap()
}

/// The servo-command model fitted on 30 recorded episodes that no test executes (indices from
/// 1,000 up), once per test binary.
fn commands() -> CommandModel {
    static MODEL: std::sync::OnceLock<CommandModel> = std::sync::OnceLock::new();
    MODEL
        .get_or_init(|| {
            let routine = PickAndPlace::default();
            let mut scene = Scene::new(routine.scene_config()).unwrap();
            let runs: Vec<Recorded> =
                (1000..1030).map(|i| run_episode(&routine, &mut scene, i, RUN_SEED).unwrap()).collect();
            CommandModel::fit(
                &routine.layout(),
                runs.iter().map(|r| CommandEpisode {
                    states: &r.episode.states,
                    actions: &r.episode.actions,
                    commands: &r.episode.commands,
                }),
            )
            .unwrap()
        })
        .clone()
}

#[test]
fn the_learned_mapping_places_the_recorded_plans_without_looking_ahead() {
    let fit = commands().fit_report();
    assert!(fit.mae_rad < 0.5 * fit.delta_mae_rad, "the fit explains the servos' lead: {fit:?}");
    for (index, stacking) in [(0, true), (1, false)] {
        let mut f = fixture(index);
        let before = f.scene.restores();
        let out = f.run(CLOSED, CommandMapping::Learned);
        assert_eq!(f.scene.restores(), before, "a robot-like mapping restores no snapshot");
        assert!(out.success, "episode {index}: {:?}", out.judgement);
        assert_eq!(out.task.stacking, stacking);
        // Tracking does look ahead: the counter counts.
        f.run(CLOSED, TRACK);
        assert!(f.scene.restores() > before, "Track tries each step on a snapshot");
    }
}

#[test]
fn the_learned_mapping_needs_its_model() {
    let layout = PickAndPlace::default().layout();
    let e = Executor::new(layout, ExecConfig::default()).unwrap_err();
    assert!(e.to_string().contains("CommandModel"), "{e}");
}

const CLOSED: Mode = Mode::ClosedLoop { replan_every: None };
const TRACK: CommandMapping = CommandMapping::Track { newton_steps: 6 };

#[test]
fn the_oracle_reads_the_recorded_actions_off_the_states() {
    let Fixture { rec, layout, oracle, .. } = fixture(0);
    let sd = layout.state_dim();
    let states = &rec.episode.states;
    let n = states.len() / sd - 1;
    let actions = oracle.actions(&states[..n * sd], &states[sd..]).unwrap();
    // The joint changes are the recorded ones bit for bit (the same subtraction); a_mgt too.
    assert_eq!(actions, rec.episode.actions);
    assert!(actions.chunks(layout.action_dim()).any(|a| a[7] == 1.0) && actions.chunks(8).any(|a| a[7] == -1.0));
}

#[test]
fn recorded_plans_execute_to_success_with_the_oracle() {
    // Episode 0 is a stack, episode 1 a placement on the table.
    for (index, stacking) in [(0, true), (1, false)] {
        let mut f = fixture(index);
        for mode in [Mode::OpenLoop, CLOSED] {
            let out = f.run(mode, TRACK);
            assert!(out.success, "episode {index}, {mode:?}: {out:?}");
            assert_eq!(out.task.stacking, stacking);
            assert_eq!(out.judgement.on_top, stacking.then_some(true));
            assert!(out.judgement.magnet_released);
            assert_eq!(out.steps, f.planner.steps());
            assert!(out.judgement.cube_error_m < 0.01, "{mode:?}: {} m", out.judgement.cube_error_m);
            // The executed path follows the plan: the effector never strays by a centimetre.
            let worst = out.step_errors.iter().map(|e| e.effector_m).fold(0.0, f64::max);
            assert!(worst < 0.01, "episode {index}, {mode:?}: effector {worst} m off the plan");
            let sd = f.layout.state_dim();
            assert_eq!(out.executed.len(), (out.steps + 1 + 2) * sd, "s(0), the plan's steps, two settle steps");
            assert_eq!(out.planned.len(), out.steps * sd);
        }
    }
}

#[test]
fn the_plain_delta_mapping_lags_and_a_lead_makes_up_for_it() {
    // Servo targets at theta(t) + a achieve only part of a in 42 ms: the magnet never comes
    // close enough to the cube, even closed loop. A lead of 2 brings it back (measured on 100
    // episodes each of run seeds 0 and 1: 94 and 97 succeed; this one does).
    let mut f = fixture(1);
    let lagging = f.run(CLOSED, CommandMapping::Delta);
    assert!(!lagging.success && lagging.judgement.cube_error_m > 0.1, "{:?}", lagging.judgement);
    assert!(f.run(CLOSED, CommandMapping::Scaled { gain: 2.0 }).success);
}

#[test]
fn replanning_from_the_observed_state_counts_its_replans() {
    let mut f = fixture(1);
    let out = f.run(Mode::ClosedLoop { replan_every: Some(5) }, TRACK);
    assert!(out.success, "{out:?}");
    assert_eq!(out.replans, (f.planner.steps() - 1) / 5);
}

#[test]
fn a_snapshot_start_continues_from_the_recorded_state() {
    let mut f = fixture(1);
    f.scene.reset(causarm_datagen::episode_seed(RUN_SEED, 1)).unwrap();
    let snapshot = f.scene.snapshot();
    let from_seed = f.run(CLOSED, TRACK);
    let exec = executor(&f.layout, CLOSED, TRACK);
    let from_state =
        exec.execute(&mut f.scene, Start::State(&snapshot), f.planner.goal(), &f.planner, &f.oracle).unwrap();
    assert_eq!(from_seed, from_state);
}

#[test]
fn bad_plans_are_judged_failures() {
    let Fixture { mut scene, rec, layout, planner, oracle, start } = fixture(1);
    let sd = layout.state_dim();
    let exec = executor(&layout, CLOSED, TRACK);

    // The goal 30 cm away from where the recorded plan puts the cube.
    let mut far = planner.goal().to_vec();
    let cube = layout.state_range(OBJECT1_POSITION).unwrap();
    let moved = if (far[cube.start] - planner.start()[cube.start]).abs() > 1e-3 { cube } else { 6..9 };
    far[moved.start] += 0.3;
    let out = exec.execute(&mut scene, start, &far, &planner, &oracle).unwrap();
    assert!(!out.success && out.judgement.magnet_released);
    assert!((out.judgement.cube_error_m - 0.3).abs() < 0.02, "{:?}", out.judgement);

    // The magnet never released: the plan keeps mgt = 1 after the switch-on.
    let mgt = layout.state_range(MAGNET).unwrap().start;
    let mut held = rec.episode.states.clone();
    let on = held.chunks(sd).position(|s| s[mgt] == 1.0).unwrap();
    held.chunks_mut(sd).skip(on).for_each(|s| s[mgt] = 1.0);
    let stuck = RecordedPlanner::new(layout.clone(), held).unwrap();
    let out = exec.execute(&mut scene, start, planner.goal(), &stuck, &oracle).unwrap();
    assert!(!out.success && !out.judgement.magnet_released, "{:?}", out.judgement);

    // The straight line knows nothing of the magnet: the cube stays where it was.
    let line = StraightLine::new(layout.clone(), 20).unwrap();
    let out = exec.execute(&mut scene, start, planner.goal(), &line, &oracle).unwrap();
    assert!(!out.success && out.judgement.cube_error_m > 0.05, "{:?}", out.judgement);
    assert_eq!(out.steps, 20);
}

/// A planner that returns a fixed plan, whatever it is asked.
struct Fixed(Layout, Plan);

impl Planner for Fixed {
    fn layout(&self) -> &Layout {
        &self.0
    }
    fn plan(&self, _: &PlanRequest<'_>) -> Result<Plan> {
        Ok(self.1.clone())
    }
}

#[test]
fn plans_of_the_wrong_width_length_or_values_are_clear_errors() {
    let Fixture { mut scene, rec, layout, planner, oracle, start } = fixture(1);
    let sd = layout.state_dim();
    let exec = executor(&layout, CLOSED, TRACK);
    let goal = planner.goal().to_vec();

    // Another layout's width (experiment 2's states are 23 wide, experiment 3's 26).
    let narrow = Layout::experiment_2();
    let plan = Plan::new(&narrow, vec![0.0; 3 * narrow.state_dim()]).unwrap();
    let e = exec.execute(&mut scene, start, &goal, &Fixed(layout.clone(), plan), &oracle).unwrap_err();
    assert!(matches!(e, PlanError::Width { expected: 26, got: 23, .. }), "{e}");
    assert!(e.to_string().contains("plan has 23 values per state, the layout has 26"), "{e}");

    // A plan longer than the executor's budget.
    let short =
        Executor::new(layout.clone(), ExecConfig { max_steps: 5, mapping: TRACK, ..ExecConfig::default() }).unwrap();
    let e = short.execute(&mut scene, start, &goal, &planner, &oracle).unwrap_err();
    assert!(matches!(e, PlanError::Length { .. }) && e.to_string().contains("max_steps = 5"), "{e}");

    // Ragged, empty, NaN.
    let e = Plan::new(&layout, vec![0.0; sd + 1]).unwrap_err();
    assert!(e.to_string().contains(&format!("{} values are not a whole number of {sd}-value states", sd + 1)), "{e}");
    assert!(matches!(Plan::new(&layout, vec![]).unwrap_err(), PlanError::Length { got: 0, .. }));
    let mut states = rec.episode.states[sd..].to_vec();
    states[2 * sd + 20] = f64::NAN;
    let e = Plan::new(&layout, states).unwrap_err();
    assert_eq!(e.to_string(), "plan: row 2, column `ef_y` is NaN, not finite");

    // A goal of the wrong width, a goal that moves nothing, an action model of another layout.
    let e = exec.execute(&mut scene, start, &goal[..sd - 1], &planner, &oracle).unwrap_err();
    assert!(matches!(e, PlanError::Width { got: 25, .. }), "{e}");
    let e = exec.execute(&mut scene, start, planner.start(), &planner, &oracle).unwrap_err();
    assert!(matches!(e, PlanError::Goal(_)), "{e}");
    let other = OracleActions::new(Layout::experiment_2()).unwrap();
    let e = exec.execute(&mut scene, start, &goal, &planner, &other).unwrap_err();
    assert!(matches!(e, PlanError::LayoutMismatch { .. }), "{e}");

    // Configs.
    let bad = ExecConfig { mode: Mode::ClosedLoop { replan_every: Some(0) }, ..ExecConfig::default() };
    assert!(Executor::new(layout.clone(), bad).unwrap_err().to_string().contains("mode.replan_every"));
    let bad = ExecConfig { mapping: CommandMapping::Scaled { gain: f64::NAN }, ..ExecConfig::default() };
    assert!(Executor::new(layout.clone(), bad).unwrap_err().to_string().contains("mapping.gain"));
}

#[test]
fn the_padding_tail_of_an_edge_padded_plan_is_zero_for_the_oracle() {
    let Fixture { rec, layout, oracle, .. } = fixture(1);
    let sd = layout.state_dim();
    let mut states = rec.episode.states[sd..].to_vec();
    let true_steps = states.len() / sd;
    let last = states[states.len() - sd..].to_vec();
    while states.len() < 40 * sd {
        states.extend_from_slice(&last);
    }
    let plan = Plan::new(&layout, states).unwrap();
    let tail = padding_tail(&oracle, &plan, true_steps).unwrap();
    assert_eq!(tail.steps, 40 - true_steps);
    assert_eq!((tail.mean_norm, tail.max_norm), (Some(0.0), Some(0.0)));
    // The last true transition is no padding: measuring from one step earlier sees its motion.
    let earlier = padding_tail(&oracle, &plan, true_steps - 1).unwrap();
    assert!(earlier.norms[0] > 0.0 && earlier.norms[1..].iter().all(|&n| n == 0.0));
    let none = padding_tail(&oracle, &plan, 40).unwrap();
    assert_eq!((none.steps, none.mean_norm), (0, None));
    assert!(matches!(padding_tail(&oracle, &plan, 41).unwrap_err(), PlanError::Length { got: 41, .. }));
}
