//! What every experiment's config has, whatever its routine and models: [`Config`], the
//! [`ModelsConfig`] its models section implements, and the checks they share.

use super::experiment::Experiment;
use crate::Preset;
use anyhow::{Context, Result, bail, ensure};
use causarm_datagen::{MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig};
use causarm_models::{FmConfig, ImConfig, TrainConfig};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// What an experiment's models section must do: validate itself, naming the field at fault.
pub trait ModelsConfig: Serialize + DeserializeOwned + Clone + PartialEq + std::fmt::Debug + Default {
    /// Checks the settings a config file may get wrong; errors name the field (`models.folds`).
    fn validate(&self) -> Result<()>;
}

/// Checks the FM and IM settings experiments 2 and 3 share: folds (2 to 5 of a 5-fold split),
/// architectures and trainings, each error naming its field under `models.`.
pub fn validate_fm_im(
    folds: usize,
    fm: &FmConfig,
    fm_train: &TrainConfig,
    im: &ImConfig,
    im_train: &TrainConfig,
) -> Result<()> {
    ensure!((2..=5).contains(&folds), "models.folds must be 2 to 5 (folds of a 5-fold split), is {folds}");
    fm.validate().context("in models.fm")?;
    im.validate().context("in models.im")?;
    fm_train.validate().context("in models.fm_train")?;
    im_train.validate().context("in models.im_train")?;
    Ok(())
}

/// The settings of one experiment's run: those every experiment has, its routine `R` and its
/// models `M`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(serialize = "R: Serialize, M: ModelsConfig", deserialize = "R: Deserialize<'de>, M: ModelsConfig")
)]
pub struct Config<R, M> {
    /// Which experiment (checked against the variant that holds it).
    pub experiment: Experiment,
    /// The preset it was made from.
    pub preset: Preset,
    /// The run seed.
    pub seed: u64,
    /// Data generation.
    pub datagen: RunConfig,
    /// The routine that explores.
    pub routine: R,
    /// The model stages' settings.
    #[serde(default)]
    pub models: M,
}

impl<R: Routine + ValidateRoutine, M: ModelsConfig> Config<R, M> {
    /// Checks every section, and that the config is `experiment`'s.
    pub(crate) fn validate(&self, experiment: Experiment) -> Result<()> {
        if self.experiment != experiment {
            bail!("the config is {}'s, not {experiment}'s", self.experiment);
        }
        self.datagen.validate().context("in [datagen]")?;
        self.routine.validate_routine().context("in [routine]")?;
        self.models.validate()
    }
}

/// A routine config's own validation, whatever its type (each names its fields).
pub trait ValidateRoutine {
    /// Checks the routine's settings.
    fn validate_routine(&self) -> Result<()>;
}

macro_rules! validate_routine {
    ($($t:ty),*) => {$(
        impl ValidateRoutine for $t {
            fn validate_routine(&self) -> Result<()> {
                Ok(self.validate()?)
            }
        }
    )*};
}
validate_routine!(MotorBabbling, MagnetPlay, PickAndPlace);
