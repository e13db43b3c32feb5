//! The thesis's own figures: `docs/thesis-results.toml` (a copy of the project's reference file),
//! bundled into the binary and read once into [`Thesis`].
//!
//! Every number a report sets beside ours comes from here, by the file's own dotted key
//! (`experiment_1.fm_mae_effector_m`). The typed sections require every key the file holds and
//! refuse any it does not, so file and code cannot drift apart unnoticed; a lookup of a key the
//! file lacks is an error naming the key, never a silent "no figure".

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::OnceLock;

/// The reference file's text.
pub const THESIS_RESULTS: &str = include_str!("../docs/thesis-results.toml");

/// The thesis's figures, section by section (Chapter 5).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Thesis {
    /// Experiment 1: learning kinematics, Franka Panda, motor babbling.
    pub experiment_1: Experiment1,
    /// Experiment 2: simple intuitive physics, KUKA iiwa and magnet, one cube.
    pub experiment_2: Experiment2,
    /// Experiment 3: planning, KUKA iiwa and magnet, two cubes.
    pub experiment_3: Experiment3,
}

/// Experiment 1's setting and figures (Tables 5.1, 5.2).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // The field names are the reference file's keys, documented there.
pub struct Experiment1 {
    pub robot: String,
    pub steps: u64,
    pub substeps_per_action: u64,
    pub joint_min_rad: Vec<f64>,
    pub joint_max_rad: Vec<f64>,
    pub state: Vec<String>,
    pub fm_epochs: u64,
    pub fm_optimizer: String,
    pub fm_mae_effector_m: f64,
    pub fm_mae_joints_rad: f64,
    pub im_monolithic_adamw_mae_rad: f64,
    pub im_monolithic_adam_mae_rad: f64,
    pub im_prenet_mae_rad: f64,
    pub im_assembly_mae_rad: f64,
    pub im_theta_zero_mae_rad: f64,
    pub im_theta_sampled_mae_rad: f64,
    pub mental_simulation_trajectories: u64,
    pub mental_simulation_horizon: u64,
}

/// Experiment 2's setting and figures (Tables 5.3, 5.4, the SHAP timings).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // The field names are the reference file's keys, documented there.
pub struct Experiment2 {
    pub robot: String,
    pub episodes: u64,
    pub steps_per_episode: u64,
    pub state: Vec<String>,
    pub fm_epochs: u64,
    pub fm_mae_object_position_m: f64,
    pub fm_mae_object_rotation_rad: f64,
    pub fm_mae_object_colour: f64,
    pub fm_mae_effector_position_m: f64,
    pub fm_mae_effector_rotation_rad: f64,
    pub fm_mae_joints_rad: f64,
    pub fm_mae_magnet: f64,
    pub im_epochs: u64,
    pub im_mae_joints_rad: f64,
    pub im_mae_magnet: f64,
    pub shap_sample: u64,
    pub kernelshap_seconds: f64,
    pub deepshap_seconds: f64,
}

/// Experiment 3's setting and figures (Tables 5.5, 5.6 and the FM / IM on two cubes).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // The field names are the reference file's keys, documented there.
pub struct Experiment3 {
    pub robot: String,
    pub episodes: u64,
    pub steps_per_episode_min: u64,
    pub steps_per_episode_max: u64,
    pub train_trajectories: u64,
    pub test_trajectories: u64,
    pub state: Vec<String>,
    pub fm_epochs: u64,
    pub fm_mae_object1_position_m: f64,
    pub fm_mae_object1_rotation_rad: f64,
    pub fm_mae_object2_position_m: f64,
    pub fm_mae_object2_rotation_rad: f64,
    pub fm_mae_effector_position_m: f64,
    pub fm_mae_effector_rotation_rad: f64,
    pub fm_mae_joints_rad: f64,
    pub fm_mae_magnet: f64,
    pub im_epochs: u64,
    pub im_mae_joints_rad: f64,
    pub im_mae_magnet: f64,
    pub tm_epochs: u64,
    pub tm_variants: Vec<TmVariant>,
    pub tm_best_head_mae: BTreeMap<String, f64>,
}

/// One row of Table 5.5: a trajectory-model variant and its overall test loss L_TM^(I).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TmVariant {
    /// The variant's number in the thesis (1-8).
    pub id: u64,
    /// `lstm` or `gru`.
    pub cell: String,
    /// Recurrent layers n_r.
    pub n_r: u64,
    /// Units per layer d_r.
    pub d_r: u64,
    /// L_TM^(I) on the test split.
    pub loss: f64,
}

impl Thesis {
    /// The bundled reference file, parsed once. It is part of the binary and a test parses it, so
    /// a failure here is a bug of the build, not of the user's input.
    pub fn get() -> &'static Thesis {
        static THESIS: OnceLock<Thesis> = OnceLock::new();
        THESIS.get_or_init(|| Thesis::parse(THESIS_RESULTS).expect("the bundled thesis results parse"))
    }

    /// The figures of a reference file's text; a key missing or unknown is an error naming it.
    pub fn parse(text: &str) -> Result<Thesis> {
        toml::from_str(text).context("the thesis's reference file does not hold the figures this code reads")
    }

    /// A number of the file by its dotted key (`experiment_1.fm_mae_effector_m`,
    /// `experiment_3.tm_best_head_mae.joints_rad`); integers as floats. A key that names no number
    /// of the file is an error naming it.
    pub fn figure(&self, key: &str) -> Result<f64> {
        let mut value = serde_json::to_value(self).expect("the thesis's figures serialise");
        for part in key.split('.') {
            match value.get_mut(part) {
                Some(v) => value = v.take(),
                None => bail!("the thesis's reference file has no `{key}`"),
            }
        }
        match value.as_f64() {
            Some(v) => Ok(v),
            None => bail!("the thesis's reference file's `{key}` is not a number"),
        }
    }

    /// [`Thesis::figure`] of the bundled file, for a key written in this crate's code: a key it
    /// lacks is a bug of that code, and panics naming the key (every report row is built by the
    /// smoke tests, so such a bug cannot land).
    pub fn of(key: &str) -> f64 {
        Thesis::get().figure(key).unwrap_or_else(|e| panic!("{e:#}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_number_of_the_file_is_found_by_its_key() {
        fn leaves(prefix: &str, table: &toml::Table, out: &mut Vec<(String, f64)>) {
            for (k, v) in table {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                match v {
                    toml::Value::Float(f) => out.push((key, *f)),
                    toml::Value::Integer(i) => out.push((key, *i as f64)),
                    toml::Value::Table(t) => leaves(&key, t, out),
                    _ => {}
                }
            }
        }
        let mut all = Vec::new();
        leaves("", &THESIS_RESULTS.parse().unwrap(), &mut all);
        assert!(all.len() > 40 && all.iter().any(|(k, _)| k.matches('.').count() == 2), "{all:?}");
        for (key, value) in &all {
            assert_eq!(Thesis::get().figure(key).unwrap(), *value, "{key}");
        }
        assert_eq!(Thesis::get().experiment_3.tm_variants.len(), 8);
        for missing in ["experiment_9.nothing", "experiment_1", "experiment_1.robot", "experiment_1.fm_mae_effector"] {
            let err = Thesis::get().figure(missing).unwrap_err();
            assert!(err.to_string().contains(missing), "{err}");
        }
    }

    #[test]
    fn a_file_missing_a_key_or_with_an_unknown_one_is_refused() {
        let without = THESIS_RESULTS.replace("fm_mae_effector_m = 0.002\n", "");
        let err = format!("{:#}", Thesis::parse(&without).unwrap_err());
        assert!(err.contains("fm_mae_effector_m"), "{err}");
        let extra =
            THESIS_RESULTS.replace("fm_mae_effector_m = 0.002\n", "fm_mae_effector_m = 0.002\nnew_figure = 1.0\n");
        let err = format!("{:#}", Thesis::parse(&extra).unwrap_err());
        assert!(err.contains("new_figure"), "{err}");
    }
}
