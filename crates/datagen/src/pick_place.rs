//! Pick-and-place and stacking (experiment 3): pick one cube, carry it to a free spot on the table
//! or onto the other cube, lower it, release it. One placement per episode.

use crate::motion::{distance, horizontal_distance, reach, waypoint};
use crate::validate::Fields;
use crate::{Action, DatagenError, EpisodeStats, Policy, Routine};
use causarm_layout::Layout;
use causarm_sim::{MagnetSwitch, Observation, Robot, Scene, SceneConfig};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The pick-and-place routine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickAndPlace {
    /// Probability that the target is the top of the other cube (stacking).
    pub stack_probability: f64,
    /// Largest effector displacement commanded per step while travelling (m).
    pub travel_speed_m: f64,
    /// Largest displacement per step in the last centimetres of a descent (m).
    pub fine_speed_m: f64,
    /// Height of the carried cube's bottom above its target while travelling (m).
    pub carry_clearance_m: f64,
    /// A placement counts as a success when the cube rests within this distance of its target (m).
    pub tolerance_m: f64,
    /// Steps after the release before the episode ends, for the cube to settle.
    pub settle_steps: usize,
    /// The most steps one episode may take.
    pub max_steps: usize,
    /// The scene (two cubes).
    pub scene: SceneConfig,
}

impl Default for PickAndPlace {
    fn default() -> Self {
        PickAndPlace {
            stack_probability: 0.5,
            travel_speed_m: 0.2,
            fine_speed_m: 0.04,
            carry_clearance_m: 0.06,
            tolerance_m: 0.02,
            settle_steps: 2,
            max_steps: 60,
            scene: SceneConfig::iiwa(2),
        }
    }
}

impl Routine for PickAndPlace {
    fn name(&self) -> &'static str {
        "pick_and_place"
    }
    fn experiment(&self) -> &'static str {
        "experiment_3"
    }
    fn scene_config(&self) -> SceneConfig {
        self.scene.clone()
    }
    fn layout(&self) -> Layout {
        Layout::experiment_3()
    }
    fn max_steps(&self) -> usize {
        self.max_steps
    }
    fn config_json(&self) -> String {
        serde_json::to_string(self).expect("config serialises")
    }
    fn validate(&self) -> Result<(), DatagenError> {
        let f = Fields::new("pick_and_place");
        f.number("stack_probability", self.stack_probability, 0.0, false, 1.0)?;
        f.positive_length("travel_speed_m", self.travel_speed_m)?;
        f.positive_length("fine_speed_m", self.fine_speed_m)?;
        f.length("carry_clearance_m", self.carry_clearance_m)?;
        f.positive_length("tolerance_m", self.tolerance_m)?;
        // settle_steps: any count; the episode ends at max_steps regardless.
        f.episode_steps("max_steps", self.max_steps)?;
        f.scene(&self.scene, Robot::Iiwa14, Some(2))
    }
    fn policy(&self, rng: ChaCha8Rng) -> Box<dyn Policy> {
        Box::new(Placer {
            cfg: self.clone(),
            rng,
            plan: None,
            phase: Phase::Approach,
            stats: EpisodeStats::default(),
            failure: None,
        })
    }
}

/// The release comes when the carried cube's centre is this close to its target (m).
const RELEASE_DISTANCE_M: f64 = 0.004;

/// The descent onto a target begins when the carried cube is this close to above it (m).
const OVER_DISTANCE_M: f64 = 0.01;

/// The routine as an expert to ask at states it need not have visited (the expert of
/// DAgger-style imitation), following one placement through a run that someone else steers.
/// Its phase comes from what it sees, and one thing it remembers: not holding the cube, it
/// approaches it with the magnet on; holding it, it carries it over the target, then lowers it
/// (once over the target, it keeps lowering, as the routine does) and releases it at the
/// target. Along the routine's own path it answers with the routine's own actions (but for
/// the magnet: the routine switches it on once, the expert at every approach step).
#[derive(Debug, Clone)]
pub struct PlacementExpert {
    cfg: PickAndPlace,
    lowering: bool,
}

/// What the expert does next: where it moves the magnet and how it switches it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertStep {
    /// The point the magnet moves to in this step (where it is, for the release) (m).
    pub waypoint_m: [f64; 3],
    /// The magnet switch.
    pub magnet: MagnetSwitch,
}

impl PlacementExpert {
    /// The next step toward placing `cube` with its centre at `target_m`, seen from
    /// `observation`: where the magnet goes. For a stack, pass the centre one cube above the
    /// lower cube's current centre, as the routine's own plan follows it.
    pub fn next(&mut self, scene: &Scene, observation: &Observation, cube: usize, target_m: [f64; 3]) -> ExpertStep {
        let (obs, cfg) = (observation, &self.cfg);
        let go = |waypoint_m| ExpertStep { waypoint_m, magnet: MagnetSwitch::Keep };
        if obs.held_cube != Some(cube) {
            self.lowering = false;
            return ExpertStep { waypoint_m: cfg.approach(scene, obs, cube), magnet: MagnetSwitch::On };
        }
        self.lowering |= cfg.over_target(obs, cube, target_m);
        if !self.lowering {
            return go(cfg.carry(obs, cube, target_m));
        }
        if at_target(obs, cube, target_m) {
            return ExpertStep { waypoint_m: obs.effector_position_m, magnet: MagnetSwitch::Off };
        }
        go(cfg.lower(obs, cube, target_m))
    }

    /// [`PlacementExpert::next`] as the joint targets the routine sends: the waypoint by the
    /// routine's inverse kinematics ([`reach`](crate::reach)); the joints held for the release.
    pub fn act(&mut self, scene: &Scene, observation: &Observation, cube: usize, target_m: [f64; 3]) -> Action {
        let step = self.next(scene, observation, cube, target_m);
        let joints = match step.magnet {
            MagnetSwitch::Off => observation.joints.clone(),
            _ => reach(scene, &observation.joints, step.waypoint_m),
        };
        Action::absolute(joints).with_magnet(step.magnet).toward(step.waypoint_m)
    }
}

impl PickAndPlace {
    /// The routine as an expert for one placement ([`PlacementExpert`]).
    pub fn expert(&self) -> PlacementExpert {
        PlacementExpert { cfg: self.clone(), lowering: false }
    }

    /// The waypoint toward `cube`: above it at the carrying height, then straight down onto it.
    fn approach(&self, scene: &Scene, obs: &Observation, cube: usize) -> [f64; 3] {
        let ef = obs.effector_position_m;
        let p = obs.cubes[cube].position_m;
        let top = p[2] + scene.config().cube_size_m / 2.0;
        let above = [p[0], p[1], top + self.carry_clearance_m];
        let (goal, speed) = if horizontal_distance(ef, above) > 0.01 && ef[2] > top + 0.02 {
            (above, self.travel_speed_m)
        } else {
            ([p[0], p[1], top], self.fine_speed_m)
        };
        waypoint(ef, goal, speed)
    }

    /// Where the held cube's centre waits before its descent: above the target.
    fn over(&self, target: [f64; 3]) -> [f64; 3] {
        [target[0], target[1], target[2] + self.carry_clearance_m]
    }

    /// Whether the held cube is above its target, ready to descend.
    fn over_target(&self, obs: &Observation, cube: usize, target: [f64; 3]) -> bool {
        horizontal_distance(obs.cubes[cube].position_m, self.over(target)) < OVER_DISTANCE_M
    }

    /// The waypoint of the effector that moves the held cube (hanging where the weld caught it)
    /// to `cube_goal`, by at most `speed`.
    fn move_cube(&self, obs: &Observation, cube: usize, cube_goal: [f64; 3], speed: f64) -> [f64; 3] {
        let ef = obs.effector_position_m;
        let p = obs.cubes[cube].position_m;
        let goal = [0, 1, 2].map(|i| cube_goal[i] + (ef[i] - p[i]));
        waypoint(ef, goal, speed)
    }

    /// The waypoint that carries the held cube over its target, rising to the carrying height
    /// before travelling sideways.
    fn carry(&self, obs: &Observation, cube: usize, target: [f64; 3]) -> [f64; 3] {
        let p = obs.cubes[cube].position_m;
        let over = self.over(target);
        let lift = p[2] < over[2] - 0.02 && horizontal_distance(p, over) > 0.05;
        let goal = if lift { [p[0], p[1], over[2]] } else { over };
        self.move_cube(obs, cube, goal, self.travel_speed_m)
    }

    /// The waypoint that lowers the held cube onto its target.
    fn lower(&self, obs: &Observation, cube: usize, target: [f64; 3]) -> [f64; 3] {
        self.move_cube(obs, cube, target, self.fine_speed_m)
    }
}

/// Whether the held cube is at its target, to be released.
fn at_target(obs: &Observation, cube: usize, target: [f64; 3]) -> bool {
    distance(obs.cubes[cube].position_m, target) < RELEASE_DISTANCE_M
}

/// The plan's target now (a stack's follows the lower cube).
fn plan_target(scene: &Scene, obs: &Observation, plan: Plan) -> [f64; 3] {
    if plan.stack {
        let p = obs.cubes[1 - plan.cube].position_m;
        [p[0], p[1], p[2] + scene.config().cube_size_m]
    } else {
        plan.target
    }
}

#[derive(Debug, Clone, Copy)]
struct Plan {
    cube: usize,
    stack: bool,
    /// Target centre of the cube (for a stack: recomputed from the lower cube each step).
    target: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Approach,
    Carry,
    Lower,
    Settle(usize),
    Done,
}

struct Placer {
    cfg: PickAndPlace,
    rng: ChaCha8Rng,
    plan: Option<Plan>,
    phase: Phase,
    stats: EpisodeStats,
    failure: Option<String>,
}

/// Free spots drawn for a placement before the episode is given up (in the default scene nearly
/// every draw is free; only a cube area too small for the cubes' clearance exhausts them).
const FREE_SPOT_TRIES: usize = 10_000;

impl Placer {
    /// The cube to move and its target, or `None` when no free spot was found.
    fn choose(&mut self, obs: &Observation, scene: &Scene) -> Option<Plan> {
        let cube = self.rng.random_range(0..2usize);
        let other = &obs.cubes[1 - cube];
        let size = scene.config().cube_size_m;
        if self.rng.random_bool(self.cfg.stack_probability) {
            let p = other.position_m;
            return Some(Plan { cube, stack: true, target: [p[0], p[1], p[2] + size] });
        }
        // A free spot: away from the other cube and from where the cube is now.
        let c = scene.config();
        let min_dist = size * std::f64::consts::SQRT_2 + c.cube_gap_m;
        for _ in 0..FREE_SPOT_TRIES {
            let t = [
                self.rng.random_range(c.cube_area_x_m[0]..=c.cube_area_x_m[1]),
                self.rng.random_range(c.cube_area_y_m[0]..=c.cube_area_y_m[1]),
                size / 2.0,
            ];
            if horizontal_distance(t, other.position_m) >= min_dist
                && horizontal_distance(t, obs.cubes[cube].position_m) >= min_dist
            {
                return Some(Plan { cube, stack: false, target: t });
            }
        }
        None
    }
}

impl Policy for Placer {
    fn act(&mut self, scene: &mut Scene, obs: &Observation) -> Option<Action> {
        if obs.cubes.iter().any(|c| c.position_m[2] < -0.01) {
            self.stats.cube_fell += 1;
            return None;
        }
        let plan = match self.plan {
            Some(p) => p,
            None => {
                let Some(p) = self.choose(obs, scene) else {
                    self.failure = Some(format!(
                        "no free spot for the cube in the cube area after {FREE_SPOT_TRIES} draws \
                         (each must be {:.3} m from both cubes)",
                        scene.config().cube_size_m * std::f64::consts::SQRT_2 + scene.config().cube_gap_m
                    ));
                    return None;
                };
                self.plan = Some(p);
                p
            }
        };
        let target = plan_target(scene, obs, plan);
        match self.phase {
            Phase::Approach => {
                if obs.held_cube == Some(plan.cube) {
                    self.stats.pick_successes += 1;
                    self.phase = Phase::Carry;
                    return self.act(scene, obs);
                }
                let switch = if self.stats.pick_attempts == 0 {
                    self.stats.pick_attempts = 1;
                    MagnetSwitch::On
                } else {
                    MagnetSwitch::Keep
                };
                let w = self.cfg.approach(scene, obs, plan.cube);
                Some(Action::absolute(reach(scene, &obs.joints, w)).with_magnet(switch).toward(w))
            }
            Phase::Carry => {
                if self.cfg.over_target(obs, plan.cube, target) {
                    self.phase = Phase::Lower;
                    return self.act(scene, obs);
                }
                let w = self.cfg.carry(obs, plan.cube, target);
                Some(Action::absolute(reach(scene, &obs.joints, w)).toward(w))
            }
            Phase::Lower => {
                if at_target(obs, plan.cube, target) {
                    self.stats.place_attempts += 1;
                    self.phase = Phase::Settle(self.cfg.settle_steps);
                    let hold = Action::absolute(obs.joints.clone()).with_magnet(MagnetSwitch::Off);
                    return Some(hold.toward(obs.effector_position_m));
                }
                let w = self.cfg.lower(obs, plan.cube, target);
                Some(Action::absolute(reach(scene, &obs.joints, w)).toward(w))
            }
            Phase::Settle(0) => {
                self.phase = Phase::Done;
                if distance(obs.cubes[plan.cube].position_m, target) < self.cfg.tolerance_m {
                    self.stats.place_successes += 1;
                }
                None
            }
            Phase::Settle(n) => {
                self.phase = Phase::Settle(n - 1);
                // Lift clear of the released cube.
                let ef = obs.effector_position_m;
                let up = [ef[0], ef[1], ef[2] + 0.03];
                let w = waypoint(ef, up, self.cfg.travel_speed_m);
                Some(Action::absolute(reach(scene, &obs.joints, w)).toward(w))
            }
            Phase::Done => None,
        }
    }

    fn stats(&self) -> EpisodeStats {
        self.stats
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode_seed;
    use rand::SeedableRng;

    /// Asked along the routine's own path, the expert answers with the routine's own actions,
    /// bit for bit (the magnet aside: the routine switches it on once, the expert at every
    /// approach step), up to and including the release.
    #[test]
    fn the_expert_gives_the_routines_own_actions_on_its_own_path() {
        let routine = PickAndPlace::default();
        let mut scene = Scene::new(routine.scene_config()).unwrap();
        let (mut compared, mut released, mut stacks) = (0, 0, 0);
        for index in 0..8 {
            let mut obs = scene.reset(episode_seed(0, index)).unwrap();
            let mut expert = routine.expert();
            let mut placer = Placer {
                cfg: routine.clone(),
                rng: ChaCha8Rng::seed_from_u64(index),
                plan: None,
                phase: Phase::Approach,
                stats: EpisodeStats::default(),
                failure: None,
            };
            while let Some(action) = placer.act(&mut scene, &obs) {
                let plan = placer.plan.unwrap();
                if matches!(placer.phase, Phase::Settle(n) if n < routine.settle_steps) {
                    break;
                }
                let expert = expert.act(&scene, &obs, plan.cube, plan_target(&scene, &obs, plan));
                assert_eq!(expert.joints, action.joints, "episode {index}, phase {:?}", placer.phase);
                assert_eq!(expert.waypoint_m, action.waypoint_m, "episode {index}");
                match action.magnet {
                    MagnetSwitch::Off => {
                        assert_eq!(expert.magnet, MagnetSwitch::Off);
                        released += 1;
                        stacks += usize::from(plan.stack);
                    }
                    _ => assert_ne!(expert.magnet, MagnetSwitch::Off, "episode {index}"),
                }
                compared += 1;
                obs = scene.step(&action.command()).unwrap().observation;
            }
        }
        assert!(
            compared > 100 && released >= 6 && stacks >= 1,
            "{compared} steps, {released} releases, {stacks} stacks"
        );
    }
}
