//! Field checks shared by the routine and run configs: each failure names the field as
//! `routine.field` (for example `magnet_play.manoeuvre_steps`) and says what is wrong.

use crate::DatagenError;
use causarm_sim::{Robot, SceneConfig, SimError};

/// The largest length or speed a routine accepts (m): far beyond the arm's reach (~1.3 m), small
/// enough that no arithmetic on it overflows.
pub(crate) const MAX_LENGTH_M: f64 = 10.0;

/// The most steps an episode may have: the dataset's `step` column is a u32.
const MAX_EPISODE_STEPS: usize = u32::MAX as usize;

/// The checks of one config, whose fields are named `prefix.field`.
pub(crate) struct Fields {
    prefix: &'static str,
}

impl Fields {
    pub(crate) fn new(prefix: &'static str) -> Self {
        Fields { prefix }
    }

    pub(crate) fn error(&self, field: &str, reason: impl Into<String>) -> DatagenError {
        DatagenError::Config { field: format!("{}.{field}", self.prefix), reason: reason.into() }
    }

    /// A count of steps (or episodes) that must be at least 1.
    pub(crate) fn at_least_one(&self, field: &str, value: u64) -> Result<(), DatagenError> {
        if value == 0 { Err(self.error(field, "must be at least 1")) } else { Ok(()) }
    }

    /// The length of an episode: at least 1 step, at most what the dataset can number.
    pub(crate) fn episode_steps(&self, field: &str, value: usize) -> Result<(), DatagenError> {
        self.at_least_one(field, value as u64)?;
        if value > MAX_EPISODE_STEPS {
            return Err(self.error(field, format!("{value} steps exceed the dataset's u32 step index")));
        }
        Ok(())
    }

    /// An inclusive range of counts `[lo, hi]`, which must not be empty.
    pub(crate) fn count_range(&self, field: &str, [lo, hi]: [usize; 2]) -> Result<(), DatagenError> {
        if lo > hi { Err(self.error(field, format!("the range [{lo}, {hi}] is empty"))) } else { Ok(()) }
    }

    /// A finite number in `[min, max]`, or `(min, max]` when `min_open`.
    pub(crate) fn number(
        &self,
        field: &str,
        value: f64,
        min: f64,
        min_open: bool,
        max: f64,
    ) -> Result<(), DatagenError> {
        let above = if min_open { value > min } else { value >= min };
        if value.is_finite() && above && value <= max {
            return Ok(());
        }
        let open = if min_open { '(' } else { '[' };
        Err(self.error(field, format!("{value} is not in {open}{min}, {max}]")))
    }

    /// A length or speed that must be positive (m or m per step).
    pub(crate) fn positive_length(&self, field: &str, value: f64) -> Result<(), DatagenError> {
        self.number(field, value, 0.0, true, MAX_LENGTH_M)
    }

    /// A length that may be zero (m).
    pub(crate) fn length(&self, field: &str, value: f64) -> Result<(), DatagenError> {
        self.number(field, value, 0.0, false, MAX_LENGTH_M)
    }

    /// An interval `[lo, hi]` of finite values within `[-limit, limit]`, which must not be empty.
    pub(crate) fn interval(&self, field: &str, [lo, hi]: [f64; 2], limit: f64) -> Result<(), DatagenError> {
        for v in [lo, hi] {
            if !(v.is_finite() && v.abs() <= limit) {
                return Err(self.error(field, format!("{v} in [{lo}, {hi}] is not a finite value within +-{limit}")));
            }
        }
        if lo > hi { Err(self.error(field, format!("the interval [{lo}, {hi}] is empty"))) } else { Ok(()) }
    }

    /// The routine's scene: valid, of `robot`, with `cubes` cubes (any count when `None`).
    pub(crate) fn scene(&self, scene: &SceneConfig, robot: Robot, cubes: Option<usize>) -> Result<(), DatagenError> {
        if scene.robot != robot {
            return Err(self.error("scene.robot", format!("this routine drives the {robot}, not the {}", scene.robot)));
        }
        if let Some(n) = cubes.filter(|&n| n != scene.cubes) {
            return Err(self.error("scene.cubes", format!("this routine needs {n} cube(s), not {}", scene.cubes)));
        }
        scene.validate().map_err(|e| match e {
            SimError::Config { field, reason } => self.error(&format!("scene.{field}"), reason),
            other => self.error("scene", other.to_string()),
        })
    }
}
