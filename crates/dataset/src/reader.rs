//! Reading: a checked streaming reader per shard, and the dataset over the manifest.

use crate::error::{DatasetError, Result};
use crate::manifest::{MANIFEST_FILE, Manifest, ShardInfo, ShardPlan, sha256_file};
use crate::meta::DatasetMeta;
use crate::schema::{BATCH_ROWS, EPISODE_COLUMN, STEP_COLUMN, columns, data_type};
use crate::views::{DatasetStats, Episode, StatsAccumulator, Trajectory, Transitions};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};
use causarm_layout::Layout;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use std::collections::VecDeque;
use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// A checked block of consecutive rows of one shard (at most 8192), converted to row-major `f64`.
///
/// Every check that one row can fail has passed; whether the block's *last* row really ends its
/// episode (null action) or not (an action) is only known from the next row, so a violation there
/// is reported by the next call to the iterator that produced the block.
#[derive(Debug, Clone, PartialEq)]
pub struct RowBlock {
    /// The file row of the block's first row.
    pub first_row: u64,
    /// Each row's episode id.
    pub episode: Vec<u64>,
    /// Each row's step.
    pub step: Vec<u32>,
    /// `n x state_dim` states.
    pub states: Vec<f64>,
    /// `n x action_dim` actions; zeros on rows without an action.
    pub actions: Vec<f64>,
    /// `n x command_dim` commands; zeros on rows without an action.
    pub commands: Vec<f64>,
    /// Whether each row has an action, i.e. is not its episode's last.
    pub has_action: Vec<bool>,
}

impl RowBlock {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether the block has no row.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }
}

/// What the checker remembers of the previous row.
#[derive(Debug, Clone, Copy)]
struct PrevRow {
    row: u64,
    episode: u64,
    step: u32,
    has_action: bool,
}

/// Streams one shard as checked [`RowBlock`]s, in constant memory.
///
/// Opening checks the file is Parquet, reads the metadata ([`DatasetMeta`]) and checks every column
/// the layout names is present with the prescribed type. Iterating checks every row: no NaN or
/// infinity, `step` counting 0, 1, 2, ... within an episode, episode ids increasing, and actions
/// (and commands) null exactly on each episode's last row. The first failure is returned as an
/// error naming the file, column and row, and ends the iteration.
#[derive(Debug)]
pub struct ShardReader {
    path: PathBuf,
    meta: DatasetMeta,
    rows: u64,
    reader: ParquetRecordBatchReader,
    state_cols: Vec<String>,
    action_cols: Vec<String>,
    command_cols: Vec<String>,
    episodes: Option<Range<u64>>,
    next_row: u64,
    prev: Option<PrevRow>,
    done: bool,
}

impl ShardReader {
    /// Opens a shard file and checks its metadata and schema.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_owned();
        let file = File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| DatasetError::Corrupt {
            file: path.clone(),
            row: None,
            reason: e.to_string(),
        })?;
        let meta = DatasetMeta::from_key_values(&path, builder.metadata().file_metadata().key_value_metadata())?;
        let rows = builder.metadata().file_metadata().num_rows().max(0) as u64;
        let schema = builder.schema().clone();
        let mut indices = Vec::new();
        for (name, role) in columns(&meta.layout) {
            let (i, field) = schema
                .column_with_name(&name)
                .ok_or_else(|| DatasetError::MissingColumn { file: path.clone(), column: name.clone() })?;
            let expected = data_type(role);
            if field.data_type() != &expected {
                return Err(DatasetError::WrongType {
                    file: path.clone(),
                    column: name,
                    expected: expected.to_string(),
                    found: field.data_type().to_string(),
                });
            }
            indices.push(i);
        }
        // Only the layout's columns are decoded; extra columns (a user's annotations) are ignored.
        let mask = ProjectionMask::roots(builder.parquet_schema(), indices);
        let reader = builder
            .with_projection(mask)
            .with_batch_size(BATCH_ROWS)
            .build()
            .map_err(|e| DatasetError::Corrupt { file: path.clone(), row: None, reason: e.to_string() })?;
        let names = |v: Vec<&str>| v.into_iter().map(str::to_owned).collect::<Vec<_>>();
        let l = &meta.layout;
        Ok(ShardReader {
            state_cols: names(l.state_columns()),
            action_cols: names(l.action_columns()),
            command_cols: names(l.command_columns()),
            path,
            meta,
            rows,
            reader,
            episodes: None,
            next_row: 0,
            prev: None,
            done: false,
        })
    }

    /// Opens a shard of a dataset and checks it against its manifest entry and metadata.
    pub(crate) fn open_listed(path: PathBuf, meta: &DatasetMeta, info: &ShardInfo) -> Result<Self> {
        let mut r = ShardReader::open(&path)?;
        if &r.meta != meta {
            return Err(DatasetError::Mismatch {
                file: path,
                reason: "the shard's metadata differs from the manifest's".into(),
            });
        }
        if r.rows != info.rows {
            return Err(DatasetError::Mismatch {
                file: path,
                reason: format!("the shard has {} rows, the manifest says {}", r.rows, info.rows),
            });
        }
        r.episodes = Some(info.episode_range[0]..info.episode_range[1]);
        Ok(r)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.meta
    }

    /// The file's layout.
    pub fn layout(&self) -> &Layout {
        &self.meta.layout
    }

    /// Rows in the file, from its footer.
    pub fn num_rows(&self) -> u64 {
        self.rows
    }

    /// The shard's episodes, streamed.
    pub fn episodes(self) -> Episodes<ShardReader> {
        Episodes::new(self.meta.layout.clone(), self)
    }

    /// The shard's transitions, streamed as one [`Transitions`] per block.
    pub fn transition_batches(self) -> TransitionBatches<ShardReader> {
        TransitionBatches::new(self.meta.layout.clone(), self)
    }

    /// All the shard's transitions.
    pub fn transitions(self) -> Result<Transitions> {
        let layout = self.meta.layout.clone();
        collect_transitions(layout, 0, self.transition_batches())
    }

    fn next_block(&mut self) -> Option<Result<RowBlock>> {
        match self.reader.next() {
            Some(Ok(batch)) => Some(self.convert(&batch)),
            Some(Err(e)) => Some(Err(DatasetError::Corrupt {
                file: self.path.clone(),
                row: Some(self.next_row),
                reason: e.to_string(),
            })),
            None => self.finish().err().map(Err),
        }
    }

    /// End-of-file checks: the last row ends an episode, and the row count matches the footer.
    fn finish(&mut self) -> Result<()> {
        if let Some(p) = self.prev
            && p.has_action
        {
            return Err(self.action_on_last_row(p));
        }
        if self.next_row != self.rows {
            return Err(DatasetError::Corrupt {
                file: self.path.clone(),
                row: Some(self.next_row),
                reason: format!("decoded {} rows, the footer says {}", self.next_row, self.rows),
            });
        }
        Ok(())
    }

    fn action_on_last_row(&self, p: PrevRow) -> DatasetError {
        DatasetError::ActionMismatch {
            file: self.path.clone(),
            column: self.action_cols[0].clone(),
            row: p.row,
            episode: p.episode,
            step: p.step,
            reason: "the episode's last row has an action, so its next state is missing".into(),
        }
    }

    fn column<'a>(&self, batch: &'a RecordBatch, name: &str) -> Result<&'a dyn Array> {
        batch
            .column_by_name(name)
            .map(|a| a.as_ref())
            .ok_or_else(|| DatasetError::MissingColumn { file: self.path.clone(), column: name.to_owned() })
    }

    fn no_nulls(&self, array: &dyn Array, name: &str, first_row: u64) -> Result<()> {
        if let Some(nulls) = array.logical_nulls()
            && nulls.null_count() > 0
        {
            let i = nulls.iter().position(|valid| !valid).unwrap_or(0);
            return Err(DatasetError::UnexpectedNull {
                file: self.path.clone(),
                column: name.to_owned(),
                row: first_row + i as u64,
            });
        }
        Ok(())
    }

    fn convert(&mut self, batch: &RecordBatch) -> Result<RowBlock> {
        let first_row = self.next_row;
        let n = batch.num_rows();
        let path = self.path.clone();
        let file = || path.clone();

        let ep_col = self.column(batch, EPISODE_COLUMN)?;
        self.no_nulls(ep_col, EPISODE_COLUMN, first_row)?;
        let episode = ep_col.as_primitive::<UInt64Type>().values().to_vec();
        let st_col = self.column(batch, STEP_COLUMN)?;
        self.no_nulls(st_col, STEP_COLUMN, first_row)?;
        let step = st_col.as_primitive::<UInt32Type>().values().to_vec();

        let non_finite = |name: &str, i: usize, value: f64| DatasetError::NonFinite {
            file: file(),
            column: name.to_owned(),
            row: first_row + i as u64,
            episode: episode[i],
            step: step[i],
            value,
        };

        let sd = self.state_cols.len();
        let mut states = vec![0.0; n * sd];
        for (c, name) in self.state_cols.iter().enumerate() {
            let array = self.column(batch, name)?;
            self.no_nulls(array, name, first_row)?;
            let values = array.as_primitive::<Float64Type>().values();
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(non_finite(name, i, values[i]));
            }
            for (i, &v) in values.iter().enumerate() {
                states[i * sd + c] = v;
            }
        }

        // The first action column decides which rows have an action; every other action and
        // command column must agree row by row.
        let first = self.column(batch, &self.action_cols[0])?;
        let has_action: Vec<bool> = (0..n).map(|i| first.is_valid(i)).collect();
        let part = |cols: &[String]| -> Result<Vec<f64>> {
            let d = cols.len();
            let mut out = vec![0.0; n * d];
            for (c, name) in cols.iter().enumerate() {
                let array = self.column(batch, name)?.as_primitive::<Float64Type>();
                for (i, &has) in has_action.iter().enumerate() {
                    if array.is_valid(i) != has {
                        return Err(DatasetError::ActionMismatch {
                            file: file(),
                            column: name.clone(),
                            row: first_row + i as u64,
                            episode: episode[i],
                            step: step[i],
                            reason: format!(
                                "is {} where `{}` is {}: a row's actions and commands are null together or not at all",
                                if has { "null" } else { "not null" },
                                self.action_cols[0],
                                if has { "not null" } else { "null" }
                            ),
                        });
                    }
                    if has {
                        let v = array.value(i);
                        if !v.is_finite() {
                            return Err(non_finite(name, i, v));
                        }
                        out[i * d + c] = v;
                    }
                }
            }
            Ok(out)
        };
        let actions = part(&self.action_cols)?;
        let commands = part(&self.command_cols)?;

        for i in 0..n {
            let row = first_row + i as u64;
            let (ep, st) = (episode[i], step[i]);
            match self.prev {
                Some(p) if p.episode == ep => {
                    if !p.has_action {
                        return Err(DatasetError::NullAction {
                            file: file(),
                            column: self.action_cols[0].clone(),
                            row: p.row,
                            episode: p.episode,
                            step: p.step,
                        });
                    }
                    let expected = p.step.saturating_add(1);
                    if st != expected {
                        return Err(DatasetError::BadStep { file: file(), row, episode: ep, expected, found: st });
                    }
                }
                prev => {
                    if let Some(p) = prev {
                        if p.has_action {
                            return Err(self.action_on_last_row(p));
                        }
                        if ep < p.episode {
                            return Err(DatasetError::BadEpisode {
                                file: file(),
                                row,
                                reason: format!(
                                    "episode {ep} follows episode {}: episodes must be contiguous and in increasing order",
                                    p.episode
                                ),
                            });
                        }
                    }
                    if st != 0 {
                        return Err(DatasetError::BadStep { file: file(), row, episode: ep, expected: 0, found: st });
                    }
                    if let Some(r) = &self.episodes
                        && !r.contains(&ep)
                    {
                        return Err(DatasetError::BadEpisode {
                            file: file(),
                            row,
                            reason: format!("episode {ep} is outside the shard's range {r:?}"),
                        });
                    }
                }
            }
            self.prev = Some(PrevRow { row, episode: ep, step: st, has_action: has_action[i] });
        }
        self.next_row += n as u64;
        Ok(RowBlock { first_row, episode, step, states, actions, commands, has_action })
    }
}

impl Iterator for ShardReader {
    type Item = Result<RowBlock>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.next_block();
        if !matches!(item, Some(Ok(_))) {
            self.done = true;
        }
        item
    }
}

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

/// The last row of the previous block, whose transition (if it has an action) ends in the next.
#[derive(Debug)]
struct Carry {
    state: Vec<f64>,
    action: Vec<f64>,
    episode: u64,
    step: u32,
    has_action: bool,
}

/// Calls `f(s, a, next, episode, step)` for each transition that ends in `block`, and keeps the
/// block's last row in `carry`. Checked blocks guarantee a row with an action is followed by the
/// same episode's next step.
fn for_each_transition(
    carry: &mut Option<Carry>,
    block: &RowBlock,
    sd: usize,
    ad: usize,
    mut f: impl FnMut(&[f64], &[f64], &[f64], u64, u32),
) {
    let n = block.len();
    if n == 0 {
        return;
    }
    if let Some(c) = carry.as_ref()
        && c.has_action
    {
        f(&c.state, &c.action, &block.states[..sd], c.episode, c.step);
    }
    for j in 1..n {
        if block.has_action[j - 1] {
            let i = j - 1;
            f(
                &block.states[i * sd..j * sd],
                &block.actions[i * ad..j * ad],
                &block.states[j * sd..(j + 1) * sd],
                block.episode[i],
                block.step[i],
            );
        }
    }
    let l = n - 1;
    *carry = Some(Carry {
        state: block.states[l * sd..n * sd].to_vec(),
        action: block.actions[l * ad..n * ad].to_vec(),
        episode: block.episode[l],
        step: block.step[l],
        has_action: block.has_action[l],
    });
}

fn collect_transitions(
    layout: Layout,
    capacity: usize,
    batches: impl Iterator<Item = Result<Transitions>>,
) -> Result<Transitions> {
    let mut all = Transitions::with_capacity(layout, capacity);
    for b in batches {
        all.append(&b?);
    }
    Ok(all)
}

/// Transitions streamed one [`Transitions`] per block: see [`Dataset::transition_batches`].
#[derive(Debug)]
pub struct TransitionBatches<B> {
    layout: Layout,
    blocks: B,
    carry: Option<Carry>,
}

impl<B> TransitionBatches<B> {
    fn new(layout: Layout, blocks: B) -> Self {
        TransitionBatches { layout, blocks, carry: None }
    }
}

impl<B: Iterator<Item = Result<RowBlock>>> Iterator for TransitionBatches<B> {
    type Item = Result<Transitions>;

    fn next(&mut self) -> Option<Self::Item> {
        let block = match self.blocks.next()? {
            Ok(b) => b,
            Err(e) => return Some(Err(e)),
        };
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        let mut t = Transitions::with_capacity(self.layout.clone(), block.len());
        for_each_transition(&mut self.carry, &block, sd, ad, |s, a, next, episode, step| {
            t.states.push_f64_row(s);
            t.actions.push_f64_row(a);
            t.next_states.push_f64_row(next);
            t.episode.push(episode);
            t.step.push(step);
        });
        Some(Ok(t))
    }
}

/// Episodes streamed one at a time: see [`Dataset::episodes`].
#[derive(Debug)]
pub struct Episodes<B> {
    dims: (usize, usize, usize),
    blocks: B,
    current: Option<Episode>,
    ready: VecDeque<Episode>,
    done: bool,
}

impl<B> Episodes<B> {
    fn new(layout: Layout, blocks: B) -> Self {
        let dims = (layout.state_dim(), layout.action_dim(), layout.command_dim());
        Episodes { dims, blocks, current: None, ready: VecDeque::new(), done: false }
    }
}

impl<B: Iterator<Item = Result<RowBlock>>> Iterator for Episodes<B> {
    type Item = Result<Episode>;

    fn next(&mut self) -> Option<Self::Item> {
        let (sd, ad, cd) = self.dims;
        loop {
            if let Some(e) = self.ready.pop_front() {
                return Some(Ok(e));
            }
            if self.done {
                return None;
            }
            match self.blocks.next() {
                None => {
                    self.done = true;
                    self.ready.extend(self.current.take());
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.current = None;
                    return Some(Err(e));
                }
                Some(Ok(b)) => {
                    for i in 0..b.len() {
                        if self.current.as_ref().is_none_or(|c| c.id != b.episode[i]) {
                            self.ready.extend(self.current.take());
                            self.current = Some(Episode {
                                id: b.episode[i],
                                states: Vec::new(),
                                actions: Vec::new(),
                                commands: Vec::new(),
                            });
                        }
                        let e = self.current.as_mut().expect("set above");
                        e.states.extend_from_slice(&b.states[i * sd..(i + 1) * sd]);
                        if b.has_action[i] {
                            e.actions.extend_from_slice(&b.actions[i * ad..(i + 1) * ad]);
                            e.commands.extend_from_slice(&b.commands[i * cd..(i + 1) * cd]);
                        }
                    }
                }
            }
        }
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

/// Whether `dir` holds a dataset (has a manifest).
pub fn is_dataset(dir: impl AsRef<Path>) -> bool {
    dir.as_ref().join(MANIFEST_FILE).is_file()
}
