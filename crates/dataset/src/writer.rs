//! Writing: one shard at a time, each atomically, recorded in the manifest once complete.

use crate::error::{DatasetError, Result};
use crate::manifest::{
    HashingWriter, MANIFEST_FILE, MANIFEST_FORMAT, Manifest, ShardInfo, ShardPlan, TMP_SUFFIX, shard_file_name,
};
use crate::meta::DatasetMeta;
use crate::reader::Dataset;
use crate::schema::{BATCH_ROWS, arrow_schema, writer_properties};
use crate::views::Episode;
use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_buffer::{BooleanBuffer, NullBuffer, ScalarBuffer};
use arrow_schema::SchemaRef;
use causarm_layout::atomic::{commit_rename, tmp_path};
use parquet::arrow::ArrowWriter;
use std::fs::{self, File};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Writes a dataset directory shard by shard, and resumes an interrupted run.
///
/// Opening removes stale `*.tmp` files and reads the manifest if there is one (it must be for
/// the same metadata and plan). [`DatasetWriter::pending_shards`] then says what is left to do;
/// each shard is written with a [`ShardWriter`] and recorded with [`DatasetWriter::commit`].
/// Because shard bytes depend only on their content, a resumed run ends with the same files as
/// an uninterrupted one. One writer per directory at a time.
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    manifest: Manifest,
}

impl DatasetWriter {
    /// Opens (creating if needed) the dataset directory `dir` for a run with this metadata and plan.
    pub fn open(dir: impl AsRef<Path>, meta: DatasetMeta, plan: ShardPlan) -> Result<Self> {
        let dir = dir.as_ref().to_owned();
        meta.validate(&dir)?;
        fs::create_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
        remove_stale_tmp(&dir)?;
        let manifest_path = dir.join(MANIFEST_FILE);
        let manifest = if manifest_path.exists() {
            let mut m = Manifest::load(&dir)?;
            if m.meta != meta {
                return Err(DatasetError::Mismatch {
                    file: manifest_path,
                    reason: "the existing manifest was written for other metadata (layout, experiment, seed, config or version); use another directory".into(),
                });
            }
            if m.plan != plan {
                return Err(DatasetError::Mismatch {
                    file: manifest_path,
                    reason: format!("the existing manifest has plan {:?}, not {plan:?}", m.plan),
                });
            }
            // A listed shard whose file is gone or resized is redone rather than trusted.
            m.shards.retain(|s| {
                let path = dir.join(&s.file);
                let ok = fs::metadata(&path).map(|md| md.len() == s.bytes).unwrap_or(false);
                if !ok {
                    tracing::warn!(file = %path.display(), "shard listed in the manifest is missing or has the wrong size; it will be rewritten");
                }
                ok
            });
            m
        } else {
            Manifest { format: MANIFEST_FORMAT.to_owned(), meta, plan, shards: Vec::new() }
        };
        tracing::debug!(dir = %dir.display(), complete = manifest.shards.len(), shards = plan.num_shards(), "opened dataset for writing");
        Ok(DatasetWriter { dir, manifest })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The run's plan.
    pub fn plan(&self) -> ShardPlan {
        self.manifest.plan
    }

    /// The run's metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.manifest.meta
    }

    /// The manifest as it stands.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Whether shard `index` is complete (listed in the manifest and its file present).
    pub fn is_complete(&self, index: u64) -> bool {
        self.manifest.shards.iter().any(|s| s.index == index)
    }

    /// The shards still to write, in order.
    pub fn pending_shards(&self) -> Vec<u64> {
        (0..self.plan().num_shards()).filter(|&i| !self.is_complete(i)).collect()
    }

    /// A writer for shard `index`, which covers `plan().episodes(index)`.
    pub fn shard_writer(&self, index: u64) -> Result<ShardWriter> {
        if index >= self.plan().num_shards() {
            return Err(DatasetError::InvalidArgument(format!(
                "shard {index} is past the plan's {} shards",
                self.plan().num_shards()
            )));
        }
        ShardWriter::create(&self.dir, index, self.plan().episodes(index), &self.manifest.meta)
    }

    /// Records a finished shard in the manifest, which is rewritten atomically.
    pub fn commit(&mut self, shard: ShardInfo) -> Result<()> {
        let r = self.plan().episodes(shard.index);
        if shard.index >= self.plan().num_shards() || shard.episode_range != [r.start, r.end] {
            return Err(DatasetError::Mismatch {
                file: self.dir.join(&shard.file),
                reason: format!("shard {} does not belong to this run's plan", shard.index),
            });
        }
        self.manifest.shards.retain(|s| s.index != shard.index);
        let at = self.manifest.shards.partition_point(|s| s.index < shard.index);
        tracing::debug!(shard = shard.index, rows = shard.rows, bytes = shard.bytes, "shard committed");
        self.manifest.shards.insert(at, shard);
        self.manifest.store(&self.dir)
    }

    /// Writes shard `index` from its episodes and commits it: [`DatasetWriter::shard_writer`],
    /// [`ShardWriter::push`] for each, [`ShardWriter::finish`], [`DatasetWriter::commit`].
    pub fn write_shard<'a>(
        &mut self,
        index: u64,
        episodes: impl IntoIterator<Item = &'a Episode>,
    ) -> Result<ShardInfo> {
        let mut w = self.shard_writer(index)?;
        for e in episodes {
            w.push(e)?;
        }
        let info = w.finish()?;
        self.commit(info.clone())?;
        Ok(info)
    }

    /// Opens the dataset for reading (whatever is complete so far).
    pub fn into_dataset(self) -> Result<Dataset> {
        Dataset::open(&self.dir)
    }
}

/// Removes `shard-*.parquet.tmp` and `manifest.json.tmp` left by a killed run. Other files are
/// not ours and are left alone.
fn remove_stale_tmp(dir: &Path) -> Result<()> {
    for entry in fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let ours = name == format!("{MANIFEST_FILE}{TMP_SUFFIX}")
            || (name.starts_with("shard-") && name.ends_with(&format!(".parquet{TMP_SUFFIX}")));
        if ours {
            let path = entry.path();
            tracing::info!(file = %path.display(), "removing stale temporary file of an interrupted run");
            fs::remove_file(&path).map_err(|e| DatasetError::io(&path, e))?;
        }
    }
    Ok(())
}

/// Writes one shard: whole episodes in increasing id order, then [`ShardWriter::finish`], which
/// closes, syncs and renames `shard-NNNNN.parquet.tmp` into place. Dropping it unfinished
/// removes the temporary file.
///
/// Rows are buffered into batches of a fixed size before encoding, so memory stays bounded by
/// one row group whatever the shard's size, and the bytes do not depend on episode lengths.
#[derive(Debug)]
pub struct ShardWriter {
    index: u64,
    episodes: Range<u64>,
    path: PathBuf,
    tmp: PathBuf,
    dims: (usize, usize, usize),
    schema: SchemaRef,
    writer: Option<ArrowWriter<HashingWriter<File>>>,
    buf: Buffers,
    rows: u64,
    episode_count: u64,
    last_episode: Option<u64>,
}

/// Columnar staging for the next batch.
#[derive(Debug, Default)]
struct Buffers {
    episode: Vec<u64>,
    step: Vec<u32>,
    state: Vec<Vec<f64>>,
    action: Vec<Vec<f64>>,
    command: Vec<Vec<f64>>,
    /// Whether the row has an action (and commands): false on an episode's last row.
    valid: Vec<bool>,
}

impl ShardWriter {
    /// Starts `dir/shard-{index:05}.parquet` (written as `.tmp` until finished), which will hold
    /// episodes from `episodes` only.
    pub fn create(dir: impl AsRef<Path>, index: u64, episodes: Range<u64>, meta: &DatasetMeta) -> Result<Self> {
        let path = dir.as_ref().join(shard_file_name(index));
        meta.validate(&path)?;
        let tmp = tmp_path(&path);
        let file = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
        let schema = arrow_schema(meta);
        let writer = ArrowWriter::try_new(HashingWriter::new(file), schema.clone(), Some(writer_properties(meta)))
            .map_err(|e| DatasetError::io(&tmp, std::io::Error::other(e)))?;
        let l = &meta.layout;
        let dims = (l.state_dim(), l.action_dim(), l.command_dim());
        let buf = Buffers {
            state: vec![Vec::with_capacity(BATCH_ROWS); dims.0],
            action: vec![Vec::with_capacity(BATCH_ROWS); dims.1],
            command: vec![Vec::with_capacity(BATCH_ROWS); dims.2],
            ..Buffers::default()
        };
        Ok(ShardWriter {
            index,
            episodes,
            path,
            tmp,
            dims,
            schema,
            writer: Some(writer),
            buf,
            rows: 0,
            episode_count: 0,
            last_episode: None,
        })
    }

    /// The shard's index.
    pub fn index(&self) -> u64 {
        self.index
    }

    /// The episode ids this shard may hold.
    pub fn episode_range(&self) -> Range<u64> {
        self.episodes.clone()
    }

    /// Rows pushed so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends one episode: `states` is `rows x state_dim` (row-major, `rows >= 1`); `actions` is
    /// `(rows - 1) x action_dim` and `commands` `(rows - 1) x command_dim`, entry `t` taken in
    /// state `t`. Ids must increase from push to push and lie in the shard's range; every value
    /// must be finite. Nothing is written for a rejected episode.
    pub fn push_episode(&mut self, episode: u64, states: &[f64], actions: &[f64], commands: &[f64]) -> Result<()> {
        let (sd, ad, cd) = self.dims;
        let bad = |reason: String| DatasetError::BadInput { file: self.tmp.clone(), episode, reason };
        if !self.episodes.contains(&episode) {
            return Err(bad(format!("episode id is outside the shard's range {:?}", self.episodes)));
        }
        if let Some(last) = self.last_episode
            && episode <= last
        {
            return Err(bad(format!("episodes must be pushed in increasing id order (last was {last})")));
        }
        if states.is_empty() || !states.len().is_multiple_of(sd) {
            return Err(bad(format!("{} state values is not a positive multiple of state_dim {sd}", states.len())));
        }
        let rows = states.len() / sd;
        if rows > u32::MAX as usize {
            return Err(bad(format!("{rows} rows do not fit the u32 step column")));
        }
        if actions.len() != (rows - 1) * ad {
            return Err(bad(format!(
                "{} action values, expected (rows - 1) x action_dim = {} x {ad}",
                actions.len(),
                rows - 1
            )));
        }
        if commands.len() != (rows - 1) * cd {
            return Err(bad(format!(
                "{} command values, expected (rows - 1) x command_dim = {} x {cd}",
                commands.len(),
                rows - 1
            )));
        }
        // Checked before anything is staged, so that a rejected episode leaves the shard intact.
        let layout_cols = self.schema.fields();
        for (values, dim, col0) in [(states, sd, 2), (actions, ad, 2 + sd), (commands, cd, 2 + sd + ad)] {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                let (step, col) = (i / dim, i % dim);
                return Err(DatasetError::NonFinite {
                    file: self.tmp.clone(),
                    column: layout_cols[col0 + col].name().clone(),
                    row: self.rows + step as u64,
                    episode,
                    step: step as u32,
                    value: values[i],
                });
            }
        }
        for t in 0..rows {
            self.buf.episode.push(episode);
            self.buf.step.push(t as u32);
            for (c, col) in self.buf.state.iter_mut().enumerate() {
                col.push(states[t * sd + c]);
            }
            let has_action = t + 1 < rows;
            self.buf.valid.push(has_action);
            for (c, col) in self.buf.action.iter_mut().enumerate() {
                col.push(if has_action { actions[t * ad + c] } else { 0.0 });
            }
            for (c, col) in self.buf.command.iter_mut().enumerate() {
                col.push(if has_action { commands[t * cd + c] } else { 0.0 });
            }
            if self.buf.episode.len() == BATCH_ROWS {
                self.flush_batch()?;
            }
        }
        self.rows += rows as u64;
        self.episode_count += 1;
        self.last_episode = Some(episode);
        Ok(())
    }

    /// [`ShardWriter::push_episode`] for an [`Episode`].
    pub fn push(&mut self, episode: &Episode) -> Result<()> {
        self.push_episode(episode.id, &episode.states, &episode.actions, &episode.commands)
    }

    fn flush_batch(&mut self) -> Result<()> {
        if self.buf.episode.is_empty() {
            return Ok(());
        }
        let nulls = NullBuffer::new(BooleanBuffer::from(std::mem::take(&mut self.buf.valid)));
        let mut cols: Vec<ArrayRef> = Vec::with_capacity(self.schema.fields().len());
        cols.push(Arc::new(UInt64Array::new(ScalarBuffer::from(std::mem::take(&mut self.buf.episode)), None)));
        cols.push(Arc::new(UInt32Array::new(ScalarBuffer::from(std::mem::take(&mut self.buf.step)), None)));
        let take = |v: &mut Vec<f64>| ScalarBuffer::from(std::mem::replace(v, Vec::with_capacity(BATCH_ROWS)));
        for col in &mut self.buf.state {
            cols.push(Arc::new(Float64Array::new(take(col), None)));
        }
        for col in self.buf.action.iter_mut().chain(&mut self.buf.command) {
            cols.push(Arc::new(Float64Array::new(take(col), Some(nulls.clone()))));
        }
        let batch = RecordBatch::try_new(self.schema.clone(), cols).expect("columns match the schema by construction");
        let tmp = &self.tmp;
        self.writer
            .as_mut()
            .expect("writer is present until finish")
            .write(&batch)
            .map_err(|e| DatasetError::io(tmp, std::io::Error::other(e)))
    }

    /// Writes the footer, syncs, and renames the file into place; returns the manifest entry.
    pub fn finish(mut self) -> Result<ShardInfo> {
        self.flush_batch()?;
        let writer = self.writer.take().expect("writer is present until finish");
        let tmp = self.tmp.clone();
        let hashing = writer.into_inner().map_err(|e| DatasetError::io(&tmp, std::io::Error::other(e)))?;
        let (file, sha256, bytes) = hashing.finish();
        file.sync_all().map_err(|e| DatasetError::io(&tmp, e))?;
        drop(file);
        // The Arrow writer owns the temporary file, so the shared helper's rename step is used
        // directly: the file is synced above, then renamed and the directory synced.
        commit_rename(&tmp, &self.path)?;
        let planned = self.episodes.end - self.episodes.start;
        if self.episode_count < planned {
            tracing::debug!(
                shard = self.index,
                episodes = self.episode_count,
                planned,
                "shard holds fewer episodes than its range"
            );
        }
        Ok(ShardInfo {
            index: self.index,
            file: shard_file_name(self.index),
            episode_range: [self.episodes.start, self.episodes.end],
            episodes: self.episode_count,
            rows: self.rows,
            bytes,
            sha256,
        })
    }
}

impl Drop for ShardWriter {
    fn drop(&mut self) {
        // Unfinished (an error, or a panic in the caller): leave no partial file behind.
        if self.writer.take().is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}
