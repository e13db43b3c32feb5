//! What a dataset says about itself: the layout and the run that recorded it.

use crate::error::{DatasetError, Result};
use causarm_layout::Layout;
use parquet::file::metadata::KeyValue;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Metadata key of the layout, as JSON ([`Layout::to_json`]).
pub const KEY_LAYOUT: &str = "causarm.layout";
/// Metadata key of the experiment name (e.g. `experiment_2`).
pub const KEY_EXPERIMENT: &str = "causarm.experiment";
/// Metadata key of the robot name (e.g. `kuka_iiwa`).
pub const KEY_ROBOT: &str = "causarm.robot";
/// Metadata key of the routine that chose the actions (e.g. `motor_babbling`).
pub const KEY_ROUTINE: &str = "causarm.routine";
/// Metadata key of the run's seed, in decimal.
pub const KEY_SEED: &str = "causarm.seed";
/// Metadata key of the run's configuration text (TOML or JSON, as the caller gave it).
pub const KEY_CONFIG: &str = "causarm.config";
/// Metadata key of the version of this crate that wrote the file.
pub const KEY_VERSION: &str = "causarm.version";

/// This crate's version, written under [`KEY_VERSION`].
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The self-description every shard carries in its Parquet key-value metadata (and the manifest
/// repeats): the layout plus the run that recorded the data.
///
/// Build one with struct update syntax over [`DatasetMeta::new`]:
///
/// ```
/// use causarm_dataset::DatasetMeta;
/// use causarm_layout::Layout;
///
/// let meta = DatasetMeta { experiment: "experiment_2".into(), seed: 7, ..DatasetMeta::new(Layout::experiment_2()) };
/// assert_eq!(meta.version, causarm_dataset::CRATE_VERSION);
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// The feature layout: column names, groups, kinds and units.
    pub layout: Layout,
    /// The experiment's name.
    pub experiment: String,
    /// The robot's name.
    pub robot: String,
    /// The routine that produced the actions.
    pub routine: String,
    /// The run's seed.
    pub seed: u64,
    /// The run's configuration, verbatim (TOML or JSON text).
    pub config: String,
    /// The version of `causarm-dataset` that wrote the data.
    pub version: String,
}

impl DatasetMeta {
    /// Metadata for `layout` with empty names, seed 0, no config and this crate's version.
    pub fn new(layout: Layout) -> Self {
        DatasetMeta {
            layout,
            experiment: String::new(),
            robot: String::new(),
            routine: String::new(),
            seed: 0,
            config: String::new(),
            version: CRATE_VERSION.to_owned(),
        }
    }

    /// Checks that the layout is valid and has at least one action column (a dataset records
    /// transitions, so every row but an episode's last carries an action).
    pub fn validate(&self, file: &Path) -> Result<()> {
        self.layout.validate().map_err(|e| bad(file, KEY_LAYOUT, e.to_string()))?;
        if self.layout.action_dim() == 0 {
            return Err(bad(file, KEY_LAYOUT, "the layout has no action column".into()));
        }
        for reserved in ["episode", "step"] {
            let all = self
                .layout
                .state_columns()
                .into_iter()
                .chain(self.layout.action_columns())
                .chain(self.layout.command_columns());
            if all.into_iter().any(|c| c == reserved) {
                return Err(bad(file, KEY_LAYOUT, format!("column name `{reserved}` is reserved")));
            }
        }
        Ok(())
    }

    /// The key-value pairs written into each shard, in a fixed order (the bytes must not vary).
    pub(crate) fn to_key_values(&self) -> Vec<KeyValue> {
        [
            (KEY_LAYOUT, self.layout.to_json()),
            (KEY_EXPERIMENT, self.experiment.clone()),
            (KEY_ROBOT, self.robot.clone()),
            (KEY_ROUTINE, self.routine.clone()),
            (KEY_SEED, self.seed.to_string()),
            (KEY_CONFIG, self.config.clone()),
            (KEY_VERSION, self.version.clone()),
        ]
        .into_iter()
        .map(|(k, v)| KeyValue::new(k.to_owned(), v))
        .collect()
    }

    /// Reads the metadata back from a file's key-value pairs.
    pub(crate) fn from_key_values(file: &Path, kv: Option<&Vec<KeyValue>>) -> Result<Self> {
        let empty = Vec::new();
        let kv = kv.unwrap_or(&empty);
        let get = |key: &str| -> Result<String> {
            kv.iter()
                .find(|p| p.key == key)
                .map(|p| p.value.clone().unwrap_or_default())
                .ok_or_else(|| DatasetError::MissingMetadata { file: file.to_owned(), key: key.to_owned() })
        };
        let layout = Layout::from_json(&get(KEY_LAYOUT)?).map_err(|e| bad(file, KEY_LAYOUT, e.to_string()))?;
        let seed = get(KEY_SEED)?;
        let meta = DatasetMeta {
            layout,
            experiment: get(KEY_EXPERIMENT)?,
            robot: get(KEY_ROBOT)?,
            routine: get(KEY_ROUTINE)?,
            seed: seed.parse().map_err(|_| bad(file, KEY_SEED, format!("`{seed}` is not an unsigned integer")))?,
            config: get(KEY_CONFIG)?,
            version: get(KEY_VERSION)?,
        };
        meta.validate(file)?;
        Ok(meta)
    }
}

fn bad(file: &Path, key: &str, reason: String) -> DatasetError {
    DatasetError::BadMetadata { file: file.to_owned(), key: key.to_owned(), reason }
}
