//! The manifest (`manifest.json`): which shards are complete, and the hashing of shards.

use crate::error::{DatasetError, Result};
use crate::meta::DatasetMeta;
use causarm_layout::atomic::write_atomic;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fs::{self, File};
use std::io::{Read, Write};
use std::ops::Range;
use std::path::Path;

/// File name of the manifest inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Value of the manifest's `format` field.
pub const MANIFEST_FORMAT: &str = "causarm-dataset/1";
/// Suffix of files being written; such files are never part of a dataset and are removed when a
/// writer opens the directory. It is the suffix [`causarm_layout::atomic`] gives its temporary
/// files, through which every file here is written.
pub const TMP_SUFFIX: &str = ".tmp";

/// How a run's episodes are cut into shards: shard `i` covers episodes
/// `[i * episodes_per_shard, min((i + 1) * episodes_per_shard, total_episodes))`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardPlan {
    /// Episodes in the whole run.
    pub total_episodes: u64,
    /// Episodes per shard (the last shard may have fewer).
    pub episodes_per_shard: u64,
}

impl ShardPlan {
    /// A plan; `episodes_per_shard` must be at least 1.
    pub fn new(total_episodes: u64, episodes_per_shard: u64) -> Result<Self> {
        if episodes_per_shard == 0 {
            return Err(DatasetError::InvalidArgument("episodes_per_shard must be at least 1".into()));
        }
        Ok(ShardPlan { total_episodes, episodes_per_shard })
    }

    /// Number of shards.
    pub fn num_shards(&self) -> u64 {
        self.total_episodes.div_ceil(self.episodes_per_shard)
    }

    /// The episodes shard `shard` covers (empty past the last shard).
    pub fn episodes(&self, shard: u64) -> Range<u64> {
        let start = shard.saturating_mul(self.episodes_per_shard).min(self.total_episodes);
        start..start.saturating_add(self.episodes_per_shard).min(self.total_episodes)
    }

    /// The shard that holds `episode`.
    pub fn shard_of(&self, episode: u64) -> u64 {
        episode / self.episodes_per_shard
    }
}

/// The file name of shard `index`: `shard-00000.parquet`, zero-padded so names sort in order.
pub fn shard_file_name(index: u64) -> String {
    format!("shard-{index:05}.parquet")
}

/// One complete shard, as the manifest lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// The shard's index in the plan.
    pub index: u64,
    /// Its file name, relative to the dataset directory.
    pub file: String,
    /// The episode ids the shard covers, as `[start, end)`.
    pub episode_range: [u64; 2],
    /// Episodes actually in the file (a generator may drop a failed episode).
    pub episodes: u64,
    /// Rows (recorded states) in the file.
    pub rows: u64,
    /// File size in bytes.
    pub bytes: u64,
    /// SHA-256 of the file's bytes, lower-case hex (`sha256sum` prints the same).
    pub sha256: String,
}

impl ShardInfo {
    /// Transitions in the shard: each episode's rows but its last.
    pub fn transitions(&self) -> u64 {
        self.rows - self.episodes
    }

    /// Checks that the shard's file in `dir` has this entry's size and SHA-256: what a merge of
    /// shards written apart does before it lists them in a manifest.
    pub fn verify(&self, dir: &Path) -> Result<()> {
        let path = dir.join(&self.file);
        let mismatch = |reason: String| DatasetError::Mismatch { file: path.clone(), reason };
        let len = fs::metadata(&path).map_err(|e| DatasetError::io(&path, e))?.len();
        if len != self.bytes {
            return Err(mismatch(format!("the shard has {len} bytes, its record says {}", self.bytes)));
        }
        let found = sha256_file(&path)?;
        if found != self.sha256 {
            return Err(mismatch(format!("the shard's SHA-256 is {found}, its record says {}", self.sha256)));
        }
        Ok(())
    }
}

/// The manifest: the run's metadata and plan, and every complete shard in index order. It is
/// rewritten atomically after each shard, so it never lists a shard that is not fully on disk.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// The run's metadata (the same as in every shard).
    pub meta: DatasetMeta,
    /// How episodes are cut into shards.
    pub plan: ShardPlan,
    /// The complete shards, by increasing index.
    pub shards: Vec<ShardInfo>,
}

impl Manifest {
    /// Reads and checks `dir/manifest.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST_FILE);
        let text = fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| DatasetError::BadMetadata {
            file: path.clone(),
            key: "manifest".into(),
            reason: e.to_string(),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(DatasetError::BadMetadata {
                file: path,
                key: "format".into(),
                reason: format!("`{}` is not `{MANIFEST_FORMAT}`", m.format),
            });
        }
        m.meta.validate(&path)?;
        if m.plan.episodes_per_shard == 0 {
            return Err(DatasetError::BadMetadata {
                file: path,
                key: "plan".into(),
                reason: "episodes_per_shard is 0".into(),
            });
        }
        for pair in m.shards.windows(2) {
            if pair[0].index >= pair[1].index {
                return Err(DatasetError::BadMetadata {
                    file: path,
                    key: "shards".into(),
                    reason: "shards are not in increasing index order".into(),
                });
            }
        }
        for s in &m.shards {
            let r = m.plan.episodes(s.index);
            if s.index >= m.plan.num_shards()
                || s.episode_range != [r.start, r.end]
                || s.file != shard_file_name(s.index)
            {
                return Err(DatasetError::BadMetadata {
                    file: path,
                    key: "shards".into(),
                    reason: format!("shard {} does not match the plan", s.index),
                });
            }
        }
        Ok(m)
    }

    /// Writes `dir/manifest.json` atomically.
    pub(crate) fn store(&self, dir: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self).expect("a manifest always serialises");
        text.push('\n');
        Ok(write_atomic(dir.join(MANIFEST_FILE), text)?)
    }
}

/// A `Write` that hashes and counts what passes through it, so a shard's hash costs no second read.
#[derive(Debug)]
pub(crate) struct HashingWriter<W> {
    pub(crate) inner: W,
    hasher: Sha256,
    pub(crate) bytes: u64,
}

impl<W> HashingWriter<W> {
    pub(crate) fn new(inner: W) -> Self {
        HashingWriter { inner, hasher: Sha256::new(), bytes: 0 }
    }

    pub(crate) fn finish(self) -> (W, String, u64) {
        (self.inner, hex(&self.hasher.finalize()), self.bytes)
    }
}

impl<W: Write> Write for HashingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// SHA-256 of a file, lower-case hex.
pub(crate) fn sha256_file(path: &Path) -> Result<String> {
    let mut f = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(|e| DatasetError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
