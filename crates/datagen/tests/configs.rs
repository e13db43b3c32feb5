//! Configs that never panic: thousands of randomised and edge-case configs of every routine are
//! either refused by `validate`, with an error naming a field that was changed, or run for a few
//! steps without a panic or a hang.

use causarm_datagen::{
    DatagenError, MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig, ScenePool, generate, run_episode,
};
use causarm_layout::seed::SplitMix64;
use causarm_sim::{MAX_SUBSTEPS, Robot, Scene, SceneConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::{BTreeSet, HashMap};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Configs per routine: the edge cases first, then random ones up to this count.
const CONFIGS: usize = 10_000;
/// Steps an accepted config runs (its episode length is capped at this).
const STEPS: usize = 3;
/// A config that takes longer than this to validate and run counts as a hang.
const HANG: Duration = Duration::from_secs(30);

/// Random values around a default, and the edge cases configs get wrong.
struct Gen(SplitMix64);

impl Gen {
    fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
    fn pick<T: Copy>(&mut self, values: &[T]) -> T {
        values[(self.0.next_u64() % values.len() as u64) as usize]
    }
    /// Half the time an edge value, else the default scaled by a factor in [0, 3).
    fn real(&mut self, default: f64) -> f64 {
        if self.chance(0.5) {
            let edges =
                [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 0.0, -0.0, 1e-300, 1e300, f64::MAX, -default];
            self.pick(&edges)
        } else {
            default * 3.0 * self.uniform()
        }
    }
    fn count(&mut self, default: usize) -> usize {
        if self.chance(0.5) {
            self.pick(&[0, 1, 2, usize::MAX, u32::MAX as usize, u32::MAX as usize + 1])
        } else {
            (self.uniform() * (2 * default + 3) as f64) as usize
        }
    }
    /// A step count to run: never one that would take long (the edge cases are validated only).
    fn short_count(&mut self, default: usize) -> usize {
        self.pick(&[0, 1, 2, default, 2 * default])
    }
    fn count_range(&mut self, [lo, hi]: [usize; 2]) -> [usize; 2] {
        let r = [self.count(lo), self.count(hi)];
        if self.chance(0.5) { r } else { [r[0].min(r[1]), r[0].max(r[1])] }
    }
    fn interval(&mut self, [lo, hi]: [f64; 2]) -> [f64; 2] {
        let r =
            if self.chance(0.5) { [self.real(lo), self.real(hi)] } else { [lo + self.real(0.1), hi - self.real(0.1)] };
        if self.chance(0.3) { [r[1], r[0]] } else { r }
    }
    fn joints(&mut self, n: usize, default: f64) -> Vec<f64> {
        let n = if self.chance(0.2) { self.pick(&[0, n - 1, n + 1]) } else { n };
        (0..n)
            .map(|_| if self.chance(0.2) { self.real(default.max(0.5)) } else { default + self.uniform() - 0.5 })
            .collect()
    }

    /// Mutates some fields of `scene`, listing them in `changed` (as `scene.<field>`).
    fn scene(&mut self, scene: &mut SceneConfig, changed: &mut Vec<String>) {
        let p = 0.25;
        let mut touch = |g: &mut Gen, name: &str| {
            let hit = g.chance(p);
            if hit {
                changed.push(format!("scene.{name}"));
            }
            hit
        };
        if touch(self, "robot") {
            scene.robot = if scene.robot == Robot::Panda { Robot::Iiwa14 } else { Robot::Panda };
        }
        if touch(self, "cubes") {
            scene.cubes = self.pick(&[0, 1, 2, 3, usize::MAX]);
        }
        if touch(self, "cube_size_m") {
            scene.cube_size_m = self.real(scene.cube_size_m);
        }
        if touch(self, "cube_mass_kg") {
            scene.cube_mass_kg = self.real(scene.cube_mass_kg);
        }
        if touch(self, "cube_area_x_m") {
            scene.cube_area_x_m = self.interval(scene.cube_area_x_m);
        }
        if touch(self, "cube_area_y_m") {
            scene.cube_area_y_m = self.interval(scene.cube_area_y_m);
        }
        if touch(self, "cube_gap_m") {
            scene.cube_gap_m = self.real(scene.cube_gap_m);
        }
        if touch(self, "start_joints") {
            let home = scene.robot.home_joints();
            scene.start_joints = Some(self.joints(home.len(), 0.3));
        }
        if touch(self, "timestep_s") {
            scene.timestep_s = self.real(scene.timestep_s);
        }
        if touch(self, "substeps") {
            scene.substeps = self.pick(&[0, 1, 2, 10, 20, MAX_SUBSTEPS + 1, u32::MAX]);
        }
        if touch(self, "magnet_reach_m") {
            scene.magnet_reach_m = self.real(scene.magnet_reach_m);
        }
        if touch(self, "workspace_radius_m") {
            scene.workspace_radius_m = self.real(scene.workspace_radius_m);
        }
    }
}

/// A config to check and the fields that were changed from the default.
struct Case<R> {
    routine: R,
    changed: Vec<String>,
}

/// Changes each field of a config with probability `p`: `field!(g, p, changed, name, expr)`.
macro_rules! field {
    ($g:ident, $p:expr, $changed:ident, $cfg:ident . $name:ident = $value:expr) => {
        if $g.chance($p) {
            $cfg.$name = $value;
            $changed.push(stringify!($name).to_owned());
        }
    };
}

fn motor_babbling(g: &mut Gen, p: f64) -> Case<MotorBabbling> {
    let mut r = MotorBabbling::default();
    let mut changed = Vec::new();
    field!(g, p, changed, r.steps_per_episode = g.short_count(STEPS));
    field!(g, p, changed, r.min_rad = g.joints(8, -1.5));
    field!(g, p, changed, r.max_rad = g.joints(8, 1.5));
    field!(g, p, changed, r.sigma_fraction = g.real(0.5));
    field!(g, p, changed, r.gripper_m = g.real(0.04));
    if g.chance(p) {
        g.scene(&mut r.scene, &mut changed);
    }
    Case { routine: r, changed }
}

fn magnet_play(g: &mut Gen, p: f64) -> Case<MagnetPlay> {
    let mut r = MagnetPlay::default();
    let mut changed = Vec::new();
    field!(g, p, changed, r.steps_per_episode = g.short_count(STEPS));
    field!(g, p, changed, r.manoeuvre_steps = g.count_range([10, 100]));
    field!(g, p, changed, r.manoeuvre_sigma_m = g.real(0.2));
    field!(g, p, changed, r.manoeuvre_speed_m = g.real(0.05));
    field!(
        g,
        p,
        changed,
        r.manoeuvre_box_m = [g.interval([-0.7, 0.7]), g.interval([0.2, 0.85]), g.interval([0.1, 0.6])]
    );
    field!(g, p, changed, r.reach_annulus_m = g.interval([0.45, 0.7]));
    field!(g, p, changed, r.cooldown_steps = g.count_range([5, 20]));
    field!(g, p, changed, r.babble_spread_rad = g.real(0.3));
    field!(g, p, changed, r.approach_speed_m = g.real(0.06));
    field!(g, p, changed, r.approach_height_m = g.real(0.06));
    field!(g, p, changed, r.approach_timeout_steps = g.count(60));
    if g.chance(p) {
        g.scene(&mut r.scene, &mut changed);
    }
    Case { routine: r, changed }
}

fn pick_and_place(g: &mut Gen, p: f64) -> Case<PickAndPlace> {
    let mut r = PickAndPlace::default();
    let mut changed = Vec::new();
    field!(g, p, changed, r.stack_probability = if g.chance(0.5) { g.uniform() } else { g.real(0.5) });
    field!(g, p, changed, r.travel_speed_m = g.real(0.2));
    field!(g, p, changed, r.fine_speed_m = g.real(0.04));
    field!(g, p, changed, r.carry_clearance_m = g.real(0.06));
    field!(g, p, changed, r.tolerance_m = g.real(0.02));
    field!(g, p, changed, r.settle_steps = g.count(2));
    field!(g, p, changed, r.max_steps = g.short_count(STEPS));
    if g.chance(p) {
        g.scene(&mut r.scene, &mut changed);
    }
    Case { routine: r, changed }
}

/// The top-level field names of a config, from its serialised form.
fn field_names(value: &impl Serialize) -> BTreeSet<String> {
    match serde_json::to_value(value).unwrap() {
        serde_json::Value::Object(m) => m.keys().cloned().collect(),
        other => panic!("not a struct: {other}"),
    }
}

/// Checks that a refusal names a field of the config that was changed (the defaults are valid,
/// so the first bad field is always one of them).
fn check_refusal(prefix: &str, e: &DatagenError, changed: &[String], routine_fields: &BTreeSet<String>) {
    let DatagenError::Config { field, .. } = e else { panic!("refused with a non-config error: {e}") };
    assert!(e.to_string().contains(field.as_str()), "the message does not show the field: {e}");
    let path = field
        .strip_prefix(prefix)
        .and_then(|f| f.strip_prefix('.'))
        .unwrap_or_else(|| panic!("{field}: not {prefix}.*"));
    let mut parts = path.split('.');
    let top = parts.next().unwrap().split('[').next().unwrap();
    assert!(routine_fields.contains(top), "{field}: `{top}` is not a field of {prefix}");
    if top == "scene" {
        let scene_fields = field_names(&SceneConfig::panda());
        match parts.next() {
            // The cube placement: it depends on several scene fields together.
            None => assert!(changed.iter().any(|c| c.starts_with("scene.")), "{e}: no scene field changed"),
            Some(sub) => {
                assert!(scene_fields.contains(sub), "{field}: `{sub}` is not a scene field");
                assert!(
                    changed.iter().any(|c| c == &format!("scene.{sub}")),
                    "{e}: scene.{sub} was not changed ({changed:?})"
                );
            }
        }
    } else {
        // min_rad[j] > max_rad[j] is named by min_rad whichever of the two was changed.
        let partners: &[&str] = if top == "min_rad" || top == "max_rad" { &["min_rad", "max_rad"] } else { &[top] };
        assert!(partners.iter().any(|p| changed.iter().any(|c| c == p)), "{e}: `{top}` was not changed ({changed:?})");
    }
}

/// Acts to drive `held`: the magnet routines' later phases (manoeuvre, cooldown) need a held
/// cube, which a few steps of physics never reach; the policy is shown one it holds instead.
const PROBE_HELD: [Option<usize>; 8] = [Some(0), Some(0), None, None, None, None, None, None];

/// Drives a fresh policy through observations of a held cube and then of none, without stepping,
/// so that every phase's draws and clamps run on the config (a panic there fails the test).
fn probe_phases(routine: &dyn Routine, scene: &mut Scene, index: u64) {
    let Ok(mut obs) = scene.reset(index) else { return };
    if obs.cubes.is_empty() {
        return;
    }
    let mut policy = routine.policy(ChaCha8Rng::seed_from_u64(index));
    for held in PROBE_HELD {
        obs.held_cube = held;
        obs.magnet_on = held.is_some();
        if policy.act(scene, &obs).is_none() {
            return;
        }
    }
}

/// Validates and runs every case; fails on a panic, on a refusal that names the wrong field, and
/// (through a watchdog) on a hang.
fn check_all<R: Routine + Serialize + Clone + 'static>(
    prefix: &str,
    mut make: impl FnMut(&mut Gen, f64) -> Case<R>,
    cap: impl Fn(&mut R),
) {
    let fields = field_names(&make(&mut Gen(SplitMix64::new(0)), 0.0).routine);
    let current = Arc::new(Mutex::new((Instant::now(), String::new(), false)));
    let watchdog = {
        let current = Arc::clone(&current);
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_millis(200));
                let (since, config, done) = current.lock().unwrap().clone();
                if done {
                    return;
                }
                if since.elapsed() > HANG {
                    eprintln!("hang: a config took more than {HANG:?}: {config}");
                    std::process::exit(2);
                }
            }
        })
    };
    let mut g = Gen(SplitMix64::new(0x00C0_FF1E));
    let mut pools: HashMap<String, ScenePool> = HashMap::new();
    let (mut refused, mut ran, mut dropped) = (0usize, 0usize, 0usize);
    let mut reasons = BTreeSet::new();
    for i in 0..CONFIGS {
        // A few fields changed, or many: most configs are near the default, some far from it.
        let p = if i % 4 == 0 { 0.5 } else { 0.12 };
        let case = make(&mut g, p);
        let json = serde_json::to_string(&case.routine).unwrap();
        *current.lock().unwrap() = (Instant::now(), json.clone(), false);
        let outcome = catch_unwind(AssertUnwindSafe(|| match case.routine.validate() {
            Err(e) => Err(e),
            Ok(()) => {
                let mut routine = case.routine.clone();
                cap(&mut routine);
                let scene = routine.scene_config();
                let key = serde_json::to_string(&scene).unwrap();
                let pool = pools.entry(key).or_insert_with(|| ScenePool::new(scene).expect("a validated scene builds"));
                Ok(pool.with(|s| {
                    let recorded = run_episode(&routine, s, i as u64, 1);
                    probe_phases(&routine, s, i as u64);
                    recorded
                }))
            }
        }));
        match outcome {
            Err(_) => panic!("config {i} of {prefix} panicked: {json}"),
            Ok(Err(e)) => {
                check_refusal(prefix, &e, &case.changed, &fields);
                refused += 1;
            }
            Ok(Ok(Ok(rec))) => {
                assert!(rec.episode.actions.len() <= STEPS * 9, "more than {STEPS} steps ran");
                ran += 1;
            }
            Ok(Ok(Err(e))) => {
                let DatagenError::Episode { reason, .. } = &e else { panic!("config {i}: {e}: {json}") };
                reasons.insert(reason.split(':').next().unwrap_or_default().to_owned());
                dropped += 1;
            }
        }
    }
    current.lock().unwrap().2 = true;
    watchdog.join().unwrap();
    eprintln!("{prefix}: {refused} refused, {ran} ran, {dropped} dropped ({reasons:?}), {} scenes", pools.len());
    assert_eq!(refused + ran + dropped, CONFIGS);
    assert!(refused > CONFIGS / 10 && ran > CONFIGS / 10, "{prefix}: the generator is too one-sided");
}

#[test]
fn motor_babbling_configs_are_refused_by_name_or_run() {
    check_all("motor_babbling", motor_babbling, |r| r.steps_per_episode = r.steps_per_episode.min(STEPS));
}

#[test]
fn magnet_play_configs_are_refused_by_name_or_run() {
    check_all("magnet_play", magnet_play, |r| r.steps_per_episode = r.steps_per_episode.min(STEPS));
}

#[test]
fn pick_and_place_configs_are_refused_by_name_or_run() {
    check_all("pick_and_place", pick_and_place, |r| r.max_steps = r.max_steps.min(STEPS));
}

#[test]
fn run_configs_are_refused_by_name() {
    let mut g = Gen(SplitMix64::new(9));
    for _ in 0..CONFIGS {
        let run =
            RunConfig { episodes: g.count(5) as u64, episodes_per_shard: g.count(2) as u64, seed: g.0.next_u64() };
        match run.validate() {
            Ok(()) => assert!(run.episodes >= 1 && run.episodes_per_shard >= 1),
            Err(e) => {
                let DatagenError::Config { field, .. } = &e else { panic!("{e}") };
                let bad = if run.episodes == 0 { "run.episodes" } else { "run.episodes_per_shard" };
                assert_eq!(field, bad, "{e}");
            }
        }
    }
}

#[test]
fn the_known_panics_are_refusals_naming_the_field() {
    let e = MagnetPlay { manoeuvre_steps: [100, 10], ..MagnetPlay::default() }.validate().unwrap_err();
    assert_eq!(e.to_string(), "invalid config: magnet_play.manoeuvre_steps: the range [100, 10] is empty");
    let e = PickAndPlace { stack_probability: 1.5, ..PickAndPlace::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("pick_and_place.stack_probability: 1.5 is not in [0, 1]"), "{e}");
    let e = MagnetPlay { babble_spread_rad: -0.1, ..MagnetPlay::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("magnet_play.babble_spread_rad"), "{e}");
    let e = MotorBabbling { scene: SceneConfig::iiwa(0), ..MotorBabbling::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("motor_babbling.scene.robot"), "{e}");
    let e =
        PickAndPlace { scene: SceneConfig { timestep_s: f64::NAN, ..SceneConfig::iiwa(2) }, ..PickAndPlace::default() }
            .validate()
            .unwrap_err();
    assert!(e.to_string().contains("pick_and_place.scene.timestep_s"), "{e}");

    // `generate` refuses before it creates anything.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("refused");
    let run = RunConfig { episodes: 2, episodes_per_shard: 1, seed: 1 };
    let bad = MagnetPlay { manoeuvre_steps: [100, 10], ..MagnetPlay::default() };
    let e = generate(&bad, &dir, &run, &|_| {}).unwrap_err();
    assert!(matches!(e, DatagenError::Config { .. }), "{e}");
    let e = generate(&MagnetPlay::default(), &dir, &RunConfig { episodes_per_shard: 0, ..run }, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("run.episodes_per_shard"), "{e}");
    assert!(!dir.exists(), "generate wrote before validating");
}

#[test]
fn a_placement_with_no_free_spot_drops_the_episode_instead_of_hanging() {
    // Two cubes fit on this 12 cm line only near its ends, leaving no spot 7 cm from both.
    let scene = SceneConfig {
        cube_area_x_m: [0.0, 0.12],
        cube_area_y_m: [0.55, 0.55],
        cube_gap_m: 0.0,
        ..SceneConfig::iiwa(2)
    };
    let routine = PickAndPlace { stack_probability: 0.0, max_steps: 3, scene, ..PickAndPlace::default() };
    routine.validate().unwrap();
    let pool = ScenePool::new(routine.scene_config()).unwrap();
    let mut gave_up = 0;
    for i in 0..10 {
        match pool.with(|s| run_episode(&routine, s, i, 1)) {
            Err(DatagenError::Episode { reason, .. }) if reason.contains("no free spot") => gave_up += 1,
            // A reset that could not place both cubes, for some seeds: also a dropped episode.
            Err(DatagenError::Episode { reason, .. }) if reason.contains("cannot place") => {}
            other => panic!("episode {i}: {other:?}"),
        }
    }
    assert!(gave_up > 0, "no episode reached the placement");
}
