//! The magnet: attaching the nearest cube within reach by a weld, releasing it.

use super::Scene;
use crate::rotation::{mat_from_quat, mat_t_mul_vec, quat_conj, quat_mul};

impl Scene {
    /// Attaches the nearest cube whose centre is within reach of the magnet face.
    pub(super) fn try_attach(&mut self) {
        let face = self.data.site_xpos()[self.ids.ef_site];
        let nearest = self
            .ids
            .cube_bodies
            .iter()
            .enumerate()
            .map(|(i, &b)| (i, dist(self.data.xpos()[b], face)))
            .filter(|&(_, d)| d <= self.config.magnet_reach_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((cube, _)) = nearest else { return };
        let magnet = self.ids.magnet_body.expect("only called with a magnet");
        let body = self.ids.cube_bodies[cube];
        let (p_mag, q_mag) = (self.data.xpos()[magnet], self.data.xquat()[magnet]);
        let (p_cube, q_cube) = (self.data.xpos()[body], self.data.xquat()[body]);
        // The weld holds body2 (the cube) at relpose in body1's (the magnet's) frame: write the
        // pose the cube has now, or MuJoCo would pull it to the relative pose it had at qpos0.
        let rel_pos =
            mat_t_mul_vec(&mat_from_quat(q_mag), [p_cube[0] - p_mag[0], p_cube[1] - p_mag[1], p_cube[2] - p_mag[2]]);
        let rel_quat = quat_mul(quat_conj(q_mag), q_cube);
        let weld = self.ids.welds[cube];
        // SAFETY: eq_data is numeric data of an existing equality; no size or address changes.
        let eq_data = unsafe { self.data.model_mut().eq_data_mut() };
        let d = &mut eq_data[weld];
        d[0..3].copy_from_slice(&[0.0; 3]);
        d[3..6].copy_from_slice(&rel_pos);
        d[6..10].copy_from_slice(&rel_quat);
        d[10] = 1.0;
        self.data.eq_active_mut()[weld] = true as _;
        self.held = Some(cube);
        tracing::trace!(cube, "magnet attached");
    }

    pub(super) fn release(&mut self) {
        if let Some(cube) = self.held.take() {
            self.data.eq_active_mut()[self.ids.welds[cube]] = false as _;
            tracing::trace!(cube, "magnet released");
        }
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
