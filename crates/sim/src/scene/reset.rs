//! The random start state: the arm at its start configuration, the cubes at random
//! non-overlapping poses with random colours.

use super::{Observation, Scene};
use crate::{SceneConfig, SimError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

impl Scene {
    /// Puts the world in a random start state drawn from `seed`: the arm at its start
    /// configuration, cubes at random non-overlapping poses (random yaw) with random colours, the
    /// magnet off. The same seed gives the same state, bit for bit.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let poses = place_cubes(&self.config, &mut rng)?;
        self.colours = (0..self.config.cubes).map(|_| [rng.random(), rng.random(), rng.random()]).collect();

        self.data.reset();
        let start = self.clip(&self.config.start_joints());
        let ids = &self.ids;
        {
            let qpos = self.data.qpos_mut();
            for (j, &q) in start.iter().enumerate() {
                qpos[ids.qpos[j]] = q;
            }
            for (i, (xy, yaw)) in poses.iter().enumerate() {
                let a = ids.cube_qpos[i];
                qpos[a..a + 3].copy_from_slice(&[xy[0], xy[1], self.config.cube_size_m / 2.0]);
                qpos[a + 3..a + 7].copy_from_slice(&[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]);
            }
        }
        self.set_targets(&start);
        // SAFETY: only the colour of existing geoms changes; no size or address does.
        let rgba = unsafe { self.data.model_mut().geom_rgba_mut() };
        for (i, c) in self.colours.iter().enumerate() {
            rgba[self.ids.cube_geoms[i]] = [c[0] as f32, c[1] as f32, c[2] as f32, 1.0];
        }
        self.magnet_on = false;
        self.held = None;
        self.data.forward();
        self.warnings_at_reset = self.warning_count();
        Ok(self.observe())
    }
}

/// Random non-overlapping cube positions (x, y) and yaws in the table area.
pub(crate) fn place_cubes(config: &SceneConfig, rng: &mut ChaCha8Rng) -> Result<Vec<([f64; 2], f64)>, SimError> {
    const TRIES: usize = 1000;
    // Cubes are kept apart by their circumscribed circles, so no yaw can make them overlap.
    let min_dist = config.cube_size_m * std::f64::consts::SQRT_2 + config.cube_gap_m;
    let [x0, x1] = config.cube_area_x_m;
    let [y0, y1] = config.cube_area_y_m;
    let mut placed: Vec<([f64; 2], f64)> = Vec::with_capacity(config.cubes);
    let mut tries = 0;
    while placed.len() < config.cubes {
        if tries == TRIES {
            return Err(SimError::CubesDoNotFit {
                cubes: config.cubes,
                size_m: config.cube_size_m,
                x_m: config.cube_area_x_m,
                y_m: config.cube_area_y_m,
                tries,
            });
        }
        tries += 1;
        let p = [rng.random_range(x0..=x1), rng.random_range(y0..=y1)];
        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        if placed.iter().all(|(q, _)| (p[0] - q[0]).hypot(p[1] - q[1]) >= min_dist) {
            placed.push((p, yaw));
        }
    }
    Ok(placed)
}
