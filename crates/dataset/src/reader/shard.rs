//! Opening a shard: the Parquet footer, the metadata and the schema checked against the layout;
//! the reader's accessors, its streamed views and its end-of-file checks.

use super::stream::{Episodes, TransitionBatches, collect_transitions};
use super::{RowBlock, ShardReader};
use crate::error::{DatasetError, Result};
use crate::manifest::ShardInfo;
use crate::meta::DatasetMeta;
use crate::schema::{BATCH_ROWS, columns, data_type};
use crate::views::Transitions;
use causarm_layout::Layout;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::fs::File;
use std::path::{Path, PathBuf};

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
