//! The causarm observations as self-describing Parquet.
//!
//! A run of the simulator records, per episode, the states `s(0..=T)` and the actions `a(0..T)`
//! (with the commands behind them). This crate stores them as a directory of Parquet shards plus
//! a manifest, checks them on the way back in, and serves the views the models need.
//!
//! # Format
//! * One row per recorded state: `episode` (UInt64), `step` (UInt32, 0, 1, 2, ...), the layout's
//!   state columns, then its action and command columns (all Float64). Actions and commands are
//!   null on an episode's last row, which has a state but no action. A transition is two
//!   consecutive rows of one episode; a trajectory is an episode. Column names are the layout's
//!   (`theta_0`, `ef_x`, `mgt`, `a_0`, `cmd_0`, ...), so pandas, polars or DuckDB read them as is.
//! * Values are stored as f64: the simulator's ground truth survives exactly (a forward model's
//!   targets are differences of nearby states, where f32 rounding would show); the views narrow
//!   to f32 for the models.
//! * Each file's key-value metadata holds the layout as JSON under `causarm.layout`, and
//!   `causarm.experiment`, `causarm.robot`, `causarm.routine`, `causarm.seed`, `causarm.config`,
//!   `causarm.version` ([`DatasetMeta`]). The Arrow schema the writer embeds in the footer
//!   (`ARROW:schema`) carries the same keys as its schema metadata, which is where
//!   `pyarrow.parquet.read_table(f).schema.metadata` looks (it does not show the key-value list).
//! * Shard `i` (`shard-0000i.parquet`) covers the episodes `[i * per_shard, (i + 1) * per_shard)`
//!   ([`ShardPlan`]). Each is written as `.tmp`, synced and renamed; `manifest.json` ([`Manifest`])
//!   lists the complete shards with their episode ranges, row counts and SHA-256, and is itself
//!   replaced atomically. A killed run leaves no partial shard, and a rerun resumes at the first
//!   missing shard ([`DatasetWriter::pending_shards`]). Files are zstd-compressed with fixed
//!   settings and no timestamps: the same input gives the same bytes.
//!
//! # Main types
//! * [`DatasetWriter`] and [`ShardWriter`]: write shards from whole episodes, resume a run.
//! * [`Dataset`]: a directory opened through its manifest, every shard checked against the size
//!   and SHA-256 the manifest lists before anything is read ([`Dataset::open`]; a damaged shard is
//!   refused naming the file and how to regenerate it); [`ShardReader`]: one checked file.
//!   Both stream in constant memory ([`RowBlock`]s, [`Episodes`], [`TransitionBatches`]) and have
//!   load-all conveniences.
//! * Views: [`Transitions`] (`s(t)`, `a(t)`, `s(t+1)` as dense f32 [`Matrix`]es, sliceable by
//!   layout group), [`Trajectory`] per episode, [`DatasetStats`] (streaming mean/std).
//! * Splits: [`episode_folds`] by whole episodes, [`block_folds`] by contiguous blocks of one run;
//!   never shuffled rows.
//! * [`DatasetError`]: the one error type, naming the file, column and row at fault.
//!
//! ```
//! use causarm_dataset::{Dataset, DatasetMeta, DatasetWriter, Episode, ShardPlan};
//! use causarm_layout::Layout;
//!
//! let tmp = tempfile::tempdir().unwrap();
//! let dir = tmp.path().join("data");
//! let layout = Layout::experiment_1(); // 11 state, 8 action, 8 command columns
//! let meta = DatasetMeta { experiment: "experiment_1".into(), seed: 1, ..DatasetMeta::new(layout.clone()) };
//!
//! // Two episodes of 3 states (2 transitions) each, one episode per shard.
//! let mut writer = DatasetWriter::open(&dir, meta, ShardPlan::new(2, 1)?)?;
//! for shard in writer.pending_shards() {
//!     let episode = Episode {
//!         id: shard,
//!         states: vec![0.5 * shard as f64; 3 * 11],
//!         actions: vec![0.1; 2 * 8],
//!         commands: vec![0.1; 2 * 8],
//!     };
//!     writer.write_shard(shard, [&episode])?;
//! }
//!
//! let ds = Dataset::open(&dir)?;
//! assert!(ds.is_complete());
//! let t = ds.transitions()?;
//! assert_eq!(t.len(), 4);
//! assert_eq!(t.next_state_group("effector_position").unwrap().cols(), 3);
//! assert_eq!(ds.episodes().count(), 2);
//! # Ok::<(), causarm_dataset::DatasetError>(())
//! ```
#![deny(missing_docs)]

mod error;
mod folds;
mod manifest;
mod meta;
mod reader;
mod schema;
mod views;
mod writer;

pub use error::{DatasetError, Result};
pub use folds::{EpisodeFold, Fold, block_folds, episode_folds};
pub use manifest::{MANIFEST_FILE, MANIFEST_FORMAT, Manifest, ShardInfo, ShardPlan, TMP_SUFFIX, shard_file_name};
pub use meta::{
    CRATE_VERSION, DatasetMeta, KEY_CONFIG, KEY_EXPERIMENT, KEY_LAYOUT, KEY_ROBOT, KEY_ROUTINE, KEY_SEED, KEY_VERSION,
};
pub use reader::{Blocks, Dataset, Episodes, RowBlock, ShardReader, TransitionBatches, is_dataset};
pub use schema::{EPISODE_COLUMN, STEP_COLUMN};
pub use views::{DEFAULT_STD_FLOOR, DatasetStats, Episode, Matrix, NormStats, RunningStats, Trajectory, Transitions};
pub use writer::{DatasetWriter, ShardWriter};
