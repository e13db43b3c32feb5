//! Experiment 1's model settings: the `[models]` table of its `config.toml`.

use crate::Preset;
use crate::config::common::{Config, ModelsConfig};
use anyhow::{Context, Result};
use causarm_datagen::{MotorBabbling, Routine};
use causarm_models::{FmConfig, ImConfig, OptimizerConfig, TrainConfig};
use causarm_sim::Robot;
use serde::{Deserialize, Serialize};

/// Experiment 1: learning kinematics (Franka Panda, motor babbling).
pub type Exp1Config = Config<MotorBabbling, Exp1Models>;

/// Experiment 1's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp1Models {
    /// Forward model architecture.
    pub fm: FmConfig,
    /// Forward model training.
    pub fm_train: TrainConfig,
    /// Inverse model architecture (tanh; the ReLU variant swaps the activation).
    pub im: ImConfig,
    /// Monolithic IM with Adam (Table 5.2, row 2).
    pub im_adam_train: TrainConfig,
    /// Monolithic IM with AdamW (Table 5.2, row 1).
    pub im_adamw_train: TrainConfig,
    /// Base IM of the pre-computation approach.
    pub base_train: TrainConfig,
    /// Pre-network.
    pub pre_train: TrainConfig,
    /// Cross-validation folds.
    pub folds: usize,
    /// Fresh babbling trajectories for mental simulation (thesis: 30,000).
    pub mental_trajectories: u64,
    /// Steps of mental simulation (thesis: 10).
    pub mental_horizon: usize,
    /// A second data variant run through the same stages and set beside the first in the report
    /// (the `quick` preset's: the thesis's code's babbling); none when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<Box<DataVariant>>,
}

/// A second variant of experiment 1's data: another babbling routine, with the run's `[datagen]`
/// settings (episodes, seed). Its data, models, figures, `metrics.json` and `report.md` go to
/// `variants/<name>/` in the run directory, made by the same stages as the run's own; the run's
/// report sets the two side by side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataVariant {
    /// Its folder under `variants/` and its column in the report: letters, digits, `-`, `_`.
    pub name: String,
    /// What it is, in a few words, for the report.
    pub description: String,
    /// The routine that makes its data (the Panda's: the stages need experiment 1's layout).
    pub routine: MotorBabbling,
}

impl DataVariant {
    /// The thesis's code's babbling (uniform targets, servos capped at 2 rad/s) on the Panda, with
    /// `steps_per_episode` steps per episode.
    pub fn thesis_code(steps_per_episode: usize) -> Self {
        DataVariant {
            name: "capped".into(),
            description: "the thesis's code: uniform targets, servos capped at 2 rad/s".into(),
            routine: MotorBabbling { steps_per_episode, ..MotorBabbling::thesis_code(Robot::Panda) },
        }
    }

    fn validate(&self) -> Result<()> {
        let name_ok = !self.name.is_empty()
            && self.name.len() <= 64
            && self.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        anyhow::ensure!(
            name_ok,
            "models.variant.name must be 1 to 64 letters, digits, `-` or `_` (it names a folder), is {:?}",
            self.name
        );
        self.routine.validate().context("in models.variant.routine")?;
        anyhow::ensure!(
            self.routine.scene.robot == Robot::Panda,
            "models.variant.routine.scene.robot must be the panda (experiment 1's layout), is the {}",
            self.routine.scene.robot
        );
        Ok(())
    }
}

/// Experiment 1's babbling at a preset: the thesis's text's (normal targets over Table 5.1,
/// position servos) for `smoke` and `quick`, whose figures stay as they were; the thesis's code's
/// (uniform targets, servos capped at 2 rad/s) for `thesis`, because only on those data can a
/// monolithic inverse model reach Table 5.2's figures: the text's data bound every inverse model
/// by the linear-Gaussian floor that the report computes, while on the code's, with each joint
/// at its cap, the actions can be decoded below it (the report's sign-decoding row).
pub fn babbling_for_preset(preset: Preset) -> MotorBabbling {
    match preset {
        Preset::Thesis => MotorBabbling { steps_per_episode: 1000, ..MotorBabbling::thesis_code(Robot::Panda) },
        Preset::Quick => MotorBabbling { steps_per_episode: 1000, ..MotorBabbling::default() },
        Preset::Smoke => MotorBabbling { steps_per_episode: 100, ..MotorBabbling::default() },
    }
}

impl Exp1Models {
    /// The settings of a preset. `thesis` takes the thesis's epochs (Table 5.2; 60 for the FM).
    /// `quick` fits in about 15 minutes on 2 cores: the FM gets more epochs than the thesis's
    /// because it sees a tenth of the data, the inverse models fewer.
    pub fn for_preset(preset: Preset) -> Self {
        use Preset::*;
        let epochs = |smoke: usize, quick: usize, thesis: usize| match preset {
            Smoke => smoke,
            Quick => quick,
            Thesis => thesis,
        };
        let im_train = TrainConfig { epochs: epochs(2, 40, 100), ..TrainConfig::default() };
        // The thesis's AdamW(1e-3, 0.004); below the thesis preset with this crate's batches and
        // schedule, which suit the shorter runs.
        let adamw = match preset {
            Thesis => TrainConfig::thesis_im_monolithic(),
            _ => TrainConfig { optimizer: OptimizerConfig::adamw(1e-3, 0.004), ..TrainConfig::default() },
        };
        Exp1Models {
            fm: FmConfig::default(),
            fm_train: TrainConfig { epochs: epochs(2, 200, 60), ..TrainConfig::default() },
            im: ImConfig::default(),
            im_adam_train: im_train.clone(),
            im_adamw_train: TrainConfig { epochs: epochs(2, 40, 1000), ..adamw.clone() },
            base_train: im_train,
            pre_train: TrainConfig { epochs: epochs(2, 40, 4000), ..adamw },
            folds: 5,
            mental_trajectories: epochs(20, 3000, 30_000) as u64,
            mental_horizon: 10,
            // Quick sets the thesis's code's data beside the thesis's text's.
            variant: (preset == Quick).then(|| Box::new(DataVariant::thesis_code(1000))),
        }
    }
}

impl Default for Exp1Models {
    /// The `quick` preset's settings.
    fn default() -> Self {
        Exp1Models::for_preset(Preset::Quick)
    }
}

impl ModelsConfig for Exp1Models {
    fn validate(&self) -> Result<()> {
        anyhow::ensure!(
            (2..=5).contains(&self.folds),
            "models.folds must be 2 to 5 (the folds of a 5-fold split), is {}",
            self.folds
        );
        anyhow::ensure!(self.mental_horizon >= 1, "models.mental_horizon must be at least 1");
        anyhow::ensure!(self.mental_trajectories >= 1, "models.mental_trajectories must be at least 1");
        self.fm.validate().context("in models.fm")?;
        self.im.validate().context("in models.im")?;
        for (name, t) in [
            ("fm_train", &self.fm_train),
            ("im_adam_train", &self.im_adam_train),
            ("im_adamw_train", &self.im_adamw_train),
            ("base_train", &self.base_train),
            ("pre_train", &self.pre_train),
        ] {
            t.validate().with_context(|| format!("in models.{name}"))?;
        }
        if let Some(v) = &self.variant {
            v.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Experiment, ExperimentConfig};

    #[test]
    fn quick_sets_the_thesis_codes_data_beside_and_its_config_round_trips() {
        let config = ExperimentConfig::new(Experiment::One, Preset::Quick, 3).unwrap();
        let ExperimentConfig::One(c) = &config else { panic!("experiment 1") };
        let variant = c.models.variant.as_ref().expect("quick has a variant");
        assert_eq!(variant.routine.scene.servo, Some(causarm_sim::ServoConfig::thesis_code()));
        assert_eq!(variant.routine.steps_per_episode, c.routine.steps_per_episode);
        let text = config.to_toml();
        assert!(text.contains("[models.variant]"), "{text}");
        assert_eq!(ExperimentConfig::from_toml(Experiment::One, &text).unwrap(), config);
        // Smoke has none, so its config is what it was.
        let smoke = ExperimentConfig::new(Experiment::One, Preset::Smoke, 0).unwrap().to_toml();
        assert!(!smoke.contains("variant") && !smoke.contains("servo"), "{smoke}");
    }

    #[test]
    fn thesis_babbles_as_the_thesis_code_did_and_the_other_presets_as_before() {
        let thesis = babbling_for_preset(Preset::Thesis);
        assert_eq!(thesis.distribution, causarm_datagen::TargetDistribution::Uniform);
        assert_eq!(thesis.scene.servo, Some(causarm_sim::ServoConfig::thesis_code()));
        assert_eq!(thesis.steps_per_episode, 1000);
        for (preset, steps) in [(Preset::Smoke, 100), (Preset::Quick, 1000)] {
            assert_eq!(babbling_for_preset(preset), MotorBabbling { steps_per_episode: steps, ..Default::default() });
        }
        assert!(Exp1Models::for_preset(Preset::Thesis).variant.is_none());
    }

    #[test]
    fn a_bad_variant_is_refused_by_field() {
        let mut models = Exp1Models::for_preset(Preset::Quick);
        let variant = models.variant.as_mut().unwrap();
        variant.name = "../elsewhere".into();
        let e = format!("{:#}", models.validate().unwrap_err());
        assert!(e.contains("models.variant.name"), "{e}");
        let mut models = Exp1Models::for_preset(Preset::Quick);
        models.variant.as_mut().unwrap().routine = MotorBabbling::thesis_code(Robot::Iiwa14);
        let e = format!("{:#}", models.validate().unwrap_err());
        assert!(e.contains("models.variant.routine.scene.robot"), "{e}");
        let mut models = Exp1Models::for_preset(Preset::Quick);
        models.variant.as_mut().unwrap().routine.steps_per_episode = 0;
        let e = format!("{:#}", models.validate().unwrap_err());
        assert!(e.contains("motor_babbling.steps_per_episode"), "{e}");
    }
}
