//! [`Experiment`]: which of the thesis's three experiments a config, a run or a job graph is of.

use anyhow::{Result, bail};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One of the thesis's three experiments. It is written as its number (`experiment = 2` in a
/// `config.toml`, `"experiment": 2` in `jobs.json`) and named `experiment-N` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Experiment {
    /// Learning kinematics: the Franka Panda babbling.
    One,
    /// Simple intuitive physics: the KUKA iiwa and its magnet with one cube.
    Two,
    /// Planning: the KUKA iiwa placing and stacking two cubes.
    Three,
}

impl Experiment {
    /// All three, in order.
    pub const ALL: [Experiment; 3] = [Experiment::One, Experiment::Two, Experiment::Three];

    /// Its number, 1 to 3.
    pub fn number(self) -> u8 {
        match self {
            Experiment::One => 1,
            Experiment::Two => 2,
            Experiment::Three => 3,
        }
    }

    /// The experiment numbered `n`; any other number is an error naming it.
    pub fn from_number(n: i64) -> Result<Self> {
        match n {
            1 => Ok(Experiment::One),
            2 => Ok(Experiment::Two),
            3 => Ok(Experiment::Three),
            other => bail!("there is no experiment {other}; the thesis has experiments 1, 2 and 3"),
        }
    }
}

impl std::fmt::Display for Experiment {
    /// `experiment-N`, as the command line and the run directories name it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "experiment-{}", self.number())
    }
}

impl std::str::FromStr for Experiment {
    type Err = anyhow::Error;

    /// `experiment-N` (or `N`).
    fn from_str(s: &str) -> Result<Self> {
        match s.strip_prefix("experiment-").unwrap_or(s).parse::<i64>() {
            Ok(n) => Experiment::from_number(n),
            Err(_) => bail!("`{s}` is not experiment-1, experiment-2 or experiment-3"),
        }
    }
}

impl Serialize for Experiment {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_u8(self.number())
    }
}

impl<'de> Deserialize<'de> for Experiment {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let n = i64::deserialize(d)?;
        Experiment::from_number(n).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_experiment_is_written_as_its_number_and_named_on_the_command_line() {
        for e in Experiment::ALL {
            assert_eq!(e.to_string().parse::<Experiment>().unwrap(), e);
            assert_eq!(serde_json::to_string(&e).unwrap(), e.number().to_string());
            assert_eq!(serde_json::from_str::<Experiment>(&e.number().to_string()).unwrap(), e);
        }
        assert_eq!("2".parse::<Experiment>().unwrap(), Experiment::Two);
        for bad in ["experiment-4", "experiment-x", "four"] {
            assert!(bad.parse::<Experiment>().is_err(), "{bad}");
        }
        let err = serde_json::from_str::<Experiment>("0").unwrap_err();
        assert!(err.to_string().contains("no experiment 0"), "{err}");
    }
}
