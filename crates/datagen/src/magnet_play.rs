//! Magnet play (experiment 2): approach the cube with the magnet on, pick it up, manoeuvre with it,
//! release it, babble empty-handed; again and again.

use crate::babbling::local_babble;
use crate::motion::{horizontal_distance, toward};
use crate::validate::{Fields, MAX_LENGTH_M};
use crate::{Action, DatagenError, EpisodeStats, Policy, Routine};
use causarm_layout::Layout;
use causarm_sim::{MagnetSwitch, Observation, Robot, Scene, SceneConfig};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The magnet-play routine of the thesis's experiment 2 (and of its reference code).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetPlay {
    /// Steps per episode (thesis: 500).
    pub steps_per_episode: usize,
    /// Range of the number of manoeuvring steps with the cube held (thesis: 10..=100).
    pub manoeuvre_steps: [usize; 2],
    /// Standard deviation of each manoeuvre step of the target (m; thesis: 0.2).
    pub manoeuvre_sigma_m: f64,
    /// Largest effector displacement commanded per manoeuvre step (m).
    pub manoeuvre_speed_m: f64,
    /// The box the manoeuvre stays in: x, y, z ranges (m).
    pub manoeuvre_box_m: [[f64; 2]; 3],
    /// Horizontal distance from the base axis the manoeuvre keeps to (m): the annulus where the
    /// magnet reaches the table facing down (the thesis's box alone reaches near the base).
    pub reach_annulus_m: [f64; 2],
    /// Range of the number of empty-handed babbling steps after a release (thesis: 5..=20).
    pub cooldown_steps: [usize; 2],
    /// Largest joint change drawn per babbling step (rad).
    pub babble_spread_rad: f64,
    /// Largest effector displacement commanded per approach step (m).
    pub approach_speed_m: f64,
    /// Height above the cube top from which the magnet descends vertically (m).
    pub approach_height_m: f64,
    /// An approach that has not picked the cube after this many steps is abandoned.
    pub approach_timeout_steps: usize,
    /// The scene (one cube).
    pub scene: SceneConfig,
}

impl Default for MagnetPlay {
    fn default() -> Self {
        MagnetPlay {
            steps_per_episode: 500,
            manoeuvre_steps: [10, 100],
            manoeuvre_sigma_m: 0.2,
            manoeuvre_speed_m: 0.05,
            manoeuvre_box_m: [[-0.7, 0.7], [0.2, 0.85], [0.1, 0.6]],
            reach_annulus_m: [0.45, 0.7],
            cooldown_steps: [5, 20],
            babble_spread_rad: 0.3,
            approach_speed_m: 0.06,
            approach_height_m: 0.06,
            approach_timeout_steps: 60,
            scene: SceneConfig::iiwa(1),
        }
    }
}

impl Routine for MagnetPlay {
    fn name(&self) -> &'static str {
        "magnet_play"
    }
    fn experiment(&self) -> &'static str {
        "experiment_2"
    }
    fn scene_config(&self) -> SceneConfig {
        self.scene.clone()
    }
    fn layout(&self) -> Layout {
        Layout::experiment_2()
    }
    fn max_steps(&self) -> usize {
        self.steps_per_episode
    }
    fn config_json(&self) -> String {
        serde_json::to_string(self).expect("config serialises")
    }
    fn validate(&self) -> Result<(), DatagenError> {
        let f = Fields::new("magnet_play");
        f.episode_steps("steps_per_episode", self.steps_per_episode)?;
        f.count_range("manoeuvre_steps", self.manoeuvre_steps)?;
        f.length("manoeuvre_sigma_m", self.manoeuvre_sigma_m)?;
        f.positive_length("manoeuvre_speed_m", self.manoeuvre_speed_m)?;
        for (i, axis) in self.manoeuvre_box_m.iter().enumerate() {
            f.interval(&format!("manoeuvre_box_m[{i}]"), *axis, MAX_LENGTH_M)?;
        }
        f.interval("reach_annulus_m", self.reach_annulus_m, MAX_LENGTH_M)?;
        if self.reach_annulus_m[0] < 0.0 {
            return Err(
                f.error("reach_annulus_m", format!("the inner radius {} m is negative", self.reach_annulus_m[0]))
            );
        }
        f.count_range("cooldown_steps", self.cooldown_steps)?;
        f.number("babble_spread_rad", self.babble_spread_rad, 0.0, false, std::f64::consts::PI)?;
        f.positive_length("approach_speed_m", self.approach_speed_m)?;
        f.length("approach_height_m", self.approach_height_m)?;
        f.at_least_one("approach_timeout_steps", self.approach_timeout_steps as u64)?;
        f.scene(&self.scene, Robot::Iiwa14, Some(1))
    }
    fn policy(&self, rng: ChaCha8Rng) -> Box<dyn Policy> {
        Box::new(Player { cfg: self.clone(), rng, phase: Phase::Approach { steps: 0 }, stats: EpisodeStats::default() })
    }
}

#[derive(Debug, Clone, Copy)]
enum Phase {
    Approach { steps: usize },
    Manoeuvre { left: usize, target: [f64; 3] },
    Cooldown { left: usize },
}

struct Player {
    cfg: MagnetPlay,
    rng: ChaCha8Rng,
    phase: Phase,
    stats: EpisodeStats,
}

impl Player {
    fn draw(&mut self, r: [usize; 2]) -> usize {
        self.rng.random_range(r[0]..=r[1])
    }
}

impl Policy for Player {
    fn act(&mut self, scene: &mut Scene, obs: &Observation) -> Option<Action> {
        let cube = &obs.cubes[0];
        if cube.position_m[2] < -0.01 {
            self.stats.cube_fell += 1;
            return None;
        }
        let ef = obs.effector_position_m;
        match self.phase {
            Phase::Approach { steps } => {
                if obs.held_cube.is_some() {
                    self.stats.pick_successes += 1;
                    let left = self.draw(self.cfg.manoeuvre_steps);
                    self.phase = Phase::Manoeuvre { left, target: ef };
                    return self.act(scene, obs);
                }
                if steps == self.cfg.approach_timeout_steps {
                    // Give up: release (nothing is held) and babble before the next try.
                    let left = self.draw(self.cfg.cooldown_steps);
                    self.phase = Phase::Cooldown { left };
                    return Some(Action::absolute(obs.joints.clone()).with_magnet(MagnetSwitch::Off));
                }
                let switch = if steps == 0 {
                    self.stats.pick_attempts += 1;
                    MagnetSwitch::On
                } else {
                    MagnetSwitch::Keep
                };
                self.phase = Phase::Approach { steps: steps + 1 };
                let top = cube.position_m[2] + scene.config().cube_size_m / 2.0;
                let above = [cube.position_m[0], cube.position_m[1], top + self.cfg.approach_height_m];
                // Over the cube first, then straight down onto its top face.
                let goal = if horizontal_distance(ef, above) > 0.01 && ef[2] > top + 0.02 {
                    above
                } else {
                    [cube.position_m[0], cube.position_m[1], top]
                };
                let q = toward(scene, &obs.joints, ef, goal, self.cfg.approach_speed_m);
                Some(Action::absolute(q).with_magnet(switch))
            }
            Phase::Manoeuvre { left, target } => {
                if left == 0 {
                    let cool = self.draw(self.cfg.cooldown_steps);
                    self.phase = Phase::Cooldown { left: cool };
                    return Some(Action::absolute(obs.joints.clone()).with_magnet(MagnetSwitch::Off));
                }
                let step = Normal::new(0.0, self.cfg.manoeuvre_sigma_m).expect("finite sigma");
                let b = self.cfg.manoeuvre_box_m;
                let mut next = [0, 1, 2].map(|i| (target[i] + step.sample(&mut self.rng)).clamp(b[i][0], b[i][1]));
                // Keep the cube over the part of the table the magnet can reach facing down, so
                // that it can be picked up again where it falls.
                let r = next[0].hypot(next[1]);
                let [r0, r1] = self.cfg.reach_annulus_m;
                if r < r0 || r > r1 {
                    let s = r.clamp(r0, r1) / r.max(1e-9);
                    next = [next[0] * s, next[1] * s, next[2]];
                }
                self.phase = Phase::Manoeuvre { left: left - 1, target: next };
                // The random walk sets the goal; the magnet moves toward it at a bounded speed, so
                // a released cube drops rather than being thrown.
                Some(Action::absolute(toward(scene, &obs.joints, ef, next, self.cfg.manoeuvre_speed_m)))
            }
            Phase::Cooldown { left } => {
                if left == 0 {
                    self.phase = Phase::Approach { steps: 0 };
                    return self.act(scene, obs);
                }
                self.phase = Phase::Cooldown { left: left - 1 };
                // Babble, but keep the magnet off the table so the cube is not swept away.
                let mut q = local_babble(&mut self.rng, &obs.joints, self.cfg.babble_spread_rad);
                for _ in 0..10 {
                    if scene.chain().position(&q)[2] > 0.15 {
                        break;
                    }
                    q = local_babble(&mut self.rng, &obs.joints, self.cfg.babble_spread_rad);
                }
                if scene.chain().position(&q)[2] <= 0.15 {
                    q = obs.joints.clone();
                }
                Some(Action::absolute(q))
            }
        }
    }

    fn stats(&self) -> EpisodeStats {
        self.stats
    }
}
