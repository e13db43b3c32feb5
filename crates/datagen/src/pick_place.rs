//! Pick-and-place and stacking (experiment 3): pick one cube, carry it to a free spot on the table
//! or onto the other cube, lower it, release it. One placement per episode.

use crate::motion::{distance, horizontal_distance, toward};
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
        let size = scene.config().cube_size_m;
        let ef = obs.effector_position_m;
        let cube = &obs.cubes[plan.cube];
        let target = if plan.stack {
            let p = obs.cubes[1 - plan.cube].position_m;
            [p[0], p[1], p[2] + size]
        } else {
            plan.target
        };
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
                let top = cube.position_m[2] + size / 2.0;
                let above = [cube.position_m[0], cube.position_m[1], top + self.cfg.carry_clearance_m];
                let (goal, speed) = if horizontal_distance(ef, above) > 0.01 && ef[2] > top + 0.02 {
                    (above, self.cfg.travel_speed_m)
                } else {
                    ([cube.position_m[0], cube.position_m[1], top], self.cfg.fine_speed_m)
                };
                Some(Action::absolute(toward(scene, &obs.joints, ef, goal, speed)).with_magnet(switch))
            }
            Phase::Carry | Phase::Lower => {
                // The cube hangs where the weld caught it: move the effector so the cube, not the
                // effector, reaches the target.
                let offset = [0, 1, 2].map(|i| ef[i] - cube.position_m[i]);
                let over = [target[0], target[1], target[2] + self.cfg.carry_clearance_m];
                let at = |p: [f64; 3]| [0, 1, 2].map(|i| p[i] + offset[i]);
                if self.phase == Phase::Carry {
                    if horizontal_distance(cube.position_m, over) < 0.01 {
                        self.phase = Phase::Lower;
                        return self.act(scene, obs);
                    }
                    // Rise to the carrying height before travelling sideways.
                    let lift = cube.position_m[2] < over[2] - 0.02 && horizontal_distance(cube.position_m, over) > 0.05;
                    let goal = if lift { [cube.position_m[0], cube.position_m[1], over[2]] } else { over };
                    return Some(Action::absolute(toward(scene, &obs.joints, ef, at(goal), self.cfg.travel_speed_m)));
                }
                if distance(cube.position_m, target) < 0.004 {
                    self.stats.place_attempts += 1;
                    self.phase = Phase::Settle(self.cfg.settle_steps);
                    return Some(Action::absolute(obs.joints.clone()).with_magnet(MagnetSwitch::Off));
                }
                Some(Action::absolute(toward(scene, &obs.joints, ef, at(target), self.cfg.fine_speed_m)))
            }
            Phase::Settle(0) => {
                self.phase = Phase::Done;
                if distance(cube.position_m, target) < self.cfg.tolerance_m {
                    self.stats.place_successes += 1;
                }
                None
            }
            Phase::Settle(n) => {
                self.phase = Phase::Settle(n - 1);
                // Lift clear of the released cube.
                let up = [ef[0], ef[1], ef[2] + 0.03];
                Some(Action::absolute(toward(scene, &obs.joints, ef, up, self.cfg.travel_speed_m)))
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
