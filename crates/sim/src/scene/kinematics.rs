//! Kinematics queries on the scene's arm: the closed-form chain, and MuJoCo's FK and Jacobian on
//! a scratch copy of the scene.

use super::Scene;
use crate::chain::ArmChain;

impl Scene {
    /// The arm's closed-form kinematics (FK and Jacobian of the effector without a MuJoCo call),
    /// what [`Scene::solve_ik`] uses; it agrees with [`Scene::effector_pose`] and
    /// [`Scene::effector_jacobian`] to ~1e-15.
    pub fn chain(&self) -> &ArmChain {
        &self.chain
    }

    /// Forward kinematics of the effector point for a `joints` configuration (m, world frame),
    /// computed by MuJoCo on a scratch copy of the scene (the reference; [`Scene::chain`] is the
    /// fast path).
    pub fn effector_position(&mut self, joints: &[f64]) -> [f64; 3] {
        self.set_scratch(joints);
        self.scratch.kinematics();
        self.scratch.site_xpos()[self.ids.ef_site]
    }

    /// The effector frame (position, row-major rotation matrix) for a `joints` configuration.
    pub fn effector_pose(&mut self, joints: &[f64]) -> ([f64; 3], [f64; 9]) {
        self.set_scratch(joints);
        self.scratch.kinematics();
        (self.scratch.site_xpos()[self.ids.ef_site], self.scratch.site_xmat()[self.ids.ef_site])
    }

    /// The effector site's Jacobian at a `joints` configuration: translational and rotational,
    /// each 3 x joints row-major (columns in `joints` order).
    pub fn effector_jacobian(&mut self, joints: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.set_scratch(joints);
        self.scratch.kinematics();
        self.scratch.com_pos();
        let (jacp, jacr) = self.scratch.jac_site(true, true, self.ids.ef_site);
        let nv = self.scratch.model().ffi().nv as usize;
        let pick = |full: &[f64]| -> Vec<f64> {
            (0..3).flat_map(|r| self.ids.dof.iter().map(move |&d| full[r * nv + d])).collect()
        };
        (pick(&jacp), pick(&jacr))
    }

    fn set_scratch(&mut self, joints: &[f64]) {
        assert_eq!(joints.len(), self.ids.qpos.len(), "joint vector of the wrong size");
        let qpos = self.scratch.qpos_mut();
        for (j, &q) in joints.iter().enumerate() {
            qpos[self.ids.qpos[j]] = q;
        }
    }
}
