//! The dataset over its manifest: shards checked by size and SHA-256, read in order as blocks,
//! transitions, trajectories or statistics.

use super::stream::{Episodes, TransitionBatches, collect_transitions, for_each_transition};
use super::{RowBlock, ShardReader};
use crate::error::{DatasetError, Result};
use crate::manifest::{Manifest, ShardInfo, ShardPlan, sha256_file};
use crate::meta::DatasetMeta;
use crate::views::{DatasetStats, StatsAccumulator, Trajectory, Transitions};
use causarm_layout::Layout;
use std::path::{Path, PathBuf};

/// A dataset directory opened for reading through its manifest: only shards the manifest lists
/// (complete ones) are read, in index order.
///
/// [`Dataset::open`] checks every listed shard's size and SHA-256 against the manifest before it
/// returns, so every read through the handle ([`Dataset::transitions`], [`Dataset::trajectories`],
/// [`Dataset::blocks`], ...) reads the bytes that were written, or fails up front naming the damaged
/// file and how to regenerate it ([`DatasetError::ShardChanged`]); the row checks of
/// [`ShardReader`] then apply as the data are decoded. [`Dataset::open_unverified`] skips the
/// hashing, for a quick look at a large dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
}

impl Dataset {
    /// Opens `dir`: reads `manifest.json` and checks that each listed shard exists with the listed
    /// size and SHA-256. That is one sequential read of every shard at ~1.3 GB/s (SHA-NI): 7.7 ms
    /// for experiment 1's quick data (10 MB), a quarter of decoding it and nothing next to training
    /// on it (`examples/verify_cost.rs`). A shard that fails is refused with
    /// [`DatasetError::ShardChanged`].
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        let ds = Dataset::open_unverified(dir)?;
        ds.check_shards(true)?;
        Ok(ds)
    }

    /// Opens `dir` checking only that each listed shard exists with the listed size, not its hash:
    /// a damaged shard of the right size is then read as it is, and the row checks (finite values,
    /// steps, episodes) are all that stand between it and a model. For quick looks, not for stages.
    pub fn open_unverified(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_owned();
        let manifest = Manifest::load(&dir)?;
        let ds = Dataset { dir, manifest };
        ds.check_shards(false)?;
        if !ds.is_complete() {
            tracing::warn!(dir = %ds.dir.display(), complete = ds.manifest.shards.len(), shards = ds.plan().num_shards(), "dataset is incomplete");
        }
        Ok(ds)
    }

    /// Checks again that every listed shard has the listed size and SHA-256, as
    /// [`Dataset::open`] did (for a handle held while files may have changed).
    pub fn verify_shards(&self) -> Result<()> {
        self.check_shards(true)
    }

    /// Checks each listed shard's size, and with `hash` its SHA-256, against the manifest.
    fn check_shards(&self, hash: bool) -> Result<()> {
        for s in self.shards() {
            let path = self.shard_path(s);
            let changed = |what, expected: String, found: String| DatasetError::ShardChanged {
                regenerate: regenerate_hint(&self.dir, &path, self.meta()),
                file: path.clone(),
                what,
                expected,
                found,
            };
            let len = match std::fs::metadata(&path) {
                Ok(m) => m.len(),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    return Err(changed("size", format!("{} bytes", s.bytes), "no file".into()));
                }
                Err(e) => return Err(DatasetError::io(&path, e)),
            };
            if len != s.bytes {
                return Err(changed("size", format!("{} bytes", s.bytes), format!("{len} bytes")));
            }
            if hash {
                let found = sha256_file(&path)?;
                if found != s.sha256 {
                    return Err(changed("SHA-256", s.sha256.clone(), found));
                }
            }
        }
        Ok(())
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The run's metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.manifest.meta
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.manifest.meta.layout
    }

    /// The shard plan.
    pub fn plan(&self) -> ShardPlan {
        self.manifest.plan
    }

    /// The complete shards, in order.
    pub fn shards(&self) -> &[ShardInfo] {
        &self.manifest.shards
    }

    /// The path of a shard's file.
    pub fn shard_path(&self, shard: &ShardInfo) -> PathBuf {
        self.dir.join(&shard.file)
    }

    /// Whether every shard of the plan is complete.
    pub fn is_complete(&self) -> bool {
        self.manifest.shards.len() as u64 == self.plan().num_shards()
    }

    /// Rows (recorded states) in the complete shards.
    pub fn num_rows(&self) -> u64 {
        self.shards().iter().map(|s| s.rows).sum()
    }

    /// Episodes in the complete shards.
    pub fn num_episodes(&self) -> u64 {
        self.shards().iter().map(|s| s.episodes).sum()
    }

    /// Transitions in the complete shards.
    pub fn num_transitions(&self) -> u64 {
        self.shards().iter().map(ShardInfo::transitions).sum()
    }

    /// Opens shard `i` (position in [`Dataset::shards`]) with its checks against the manifest.
    pub fn shard_reader(&self, i: usize) -> Result<ShardReader> {
        let info = &self.manifest.shards[i];
        ShardReader::open_listed(self.shard_path(info), self.meta(), info)
    }

    /// Every row, shard by shard, as checked blocks: constant memory.
    pub fn blocks(&self) -> Blocks<'_> {
        Blocks { ds: self, next_shard: 0, current: None, done: false }
    }

    /// Every episode, streamed (memory: one episode at a time).
    pub fn episodes(&self) -> Episodes<Blocks<'_>> {
        Episodes::new(self.layout().clone(), self.blocks())
    }

    /// Every transition, streamed as one [`Transitions`] per block (memory: one block at a time,
    /// even for a single long episode).
    pub fn transition_batches(&self) -> TransitionBatches<Blocks<'_>> {
        TransitionBatches::new(self.layout().clone(), self.blocks())
    }

    /// All transitions in memory.
    pub fn transitions(&self) -> Result<Transitions> {
        collect_transitions(self.layout().clone(), self.num_transitions() as usize, self.transition_batches())
    }

    /// All episodes in memory as `f32` trajectories.
    pub fn trajectories(&self) -> Result<Vec<Trajectory>> {
        self.episodes().map(|e| e.map(|e| Trajectory::from_episode(&e, self.layout()))).collect()
    }

    /// Normalisation statistics, streamed over the stored `f64` values (Welford); every std is at
    /// least `std_floor` (see [`crate::DEFAULT_STD_FLOOR`]).
    pub fn stats(&self, std_floor: f64) -> Result<DatasetStats> {
        let layout = self.layout();
        let (sd, ad) = (layout.state_dim(), layout.action_dim());
        let mut acc = StatsAccumulator::new(layout);
        let mut carry = None;
        for block in self.blocks() {
            for_each_transition(&mut carry, &block?, sd, ad, |s, a, next, _, _| acc.push(s, a, next));
        }
        Ok(acc.finish(layout, std_floor))
    }

    /// The full check: every shard's size and SHA-256 against the manifest
    /// ([`Dataset::verify_shards`]), then every row through the reader's checks.
    pub fn verify(&self) -> Result<()> {
        self.verify_shards()?;
        for block in self.blocks() {
            block?;
        }
        Ok(())
    }
}

/// The blocks of every complete shard of a [`Dataset`], in order: see [`Dataset::blocks`].
#[derive(Debug)]
pub struct Blocks<'a> {
    ds: &'a Dataset,
    next_shard: usize,
    current: Option<ShardReader>,
    done: bool,
}

impl Iterator for Blocks<'_> {
    type Item = Result<RowBlock>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            if let Some(r) = &mut self.current {
                match r.next() {
                    Some(Ok(b)) => return Some(Ok(b)),
                    Some(Err(e)) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                    None => self.current = None,
                }
            }
            if self.next_shard == self.ds.shards().len() {
                self.done = true;
                break;
            }
            match self.ds.shard_reader(self.next_shard) {
                Ok(r) => self.current = Some(r),
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
            self.next_shard += 1;
        }
        None
    }
}

/// How to regenerate a damaged shard `file` of the dataset in `dir`. A data generator resumes by
/// keeping the shards the manifest lists with the right size and writing the others, to the same
/// bytes (`DatasetWriter::open`), so deleting the shard and rerunning is enough. An experiment's
/// main data (`data/`) is written by its datagen stage, which every stage runs first; other
/// directories (e.g. `data-mental/`) by a later stage of the same experiment.
fn regenerate_hint(dir: &Path, file: &Path, meta: &DatasetMeta) -> String {
    let experiment =
        meta.experiment.strip_prefix("experiment_").filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
    let rerun = match experiment {
        Some(n) if dir.file_name().is_some_and(|d| d == "data") => {
            format!(
                "rerun the experiment's datagen stage (`cargo xtask experiment-{n} --stage datagen`, with the run's --preset, --seed and --out)"
            )
        }
        Some(n) => format!(
            "rerun the experiment stage that wrote this directory (`cargo xtask experiment-{n}`, with the run's --preset, --seed and --out)"
        ),
        None => "rerun the data generation that wrote it".to_owned(),
    };
    format!(
        "To regenerate it, delete {} (or the whole directory {}) and {rerun}: data generation keeps the intact shards and rewrites the missing ones, to the same bytes.",
        file.display(),
        dir.display()
    )
}
