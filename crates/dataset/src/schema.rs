//! The Arrow/Parquet schema a layout prescribes, and the fixed writer settings.

use crate::meta::DatasetMeta;
use arrow_schema::{DataType, Field, Schema};
use causarm_layout::{FeatureKind, Layout};
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::{DEFAULT_CREATED_BY, EnabledStatistics, WriterProperties, WriterVersion};
use parquet::schema::types::ColumnPath;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Name of the episode id column (UInt64).
pub const EPISODE_COLUMN: &str = "episode";
/// Name of the step column (UInt32, 0, 1, 2, ... within an episode).
pub const STEP_COLUMN: &str = "step";

/// Rows per Arrow batch handed to the Parquet writer, and per batch decoded by the reader. The
/// writer always cuts batches at multiples of this, whatever the episode lengths, so that the
/// encoder sees the same batches for the same rows and the bytes do not depend on how a caller
/// grouped its pushes.
pub(crate) const BATCH_ROWS: usize = 8192;
/// Rows per Parquet row group (a multiple of [`BATCH_ROWS`]): bounds the writer's memory and gives
/// readers a unit to skip or parallelise over.
pub(crate) const ROW_GROUP_ROWS: usize = 8 * BATCH_ROWS;

/// One column's role in the schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Episode,
    Step,
    State,
    Action,
    Command,
}

/// The columns in file order: `episode`, `step`, states, actions, commands.
pub(crate) fn columns(layout: &Layout) -> Vec<(String, Role)> {
    let mut out = vec![(EPISODE_COLUMN.to_owned(), Role::Episode), (STEP_COLUMN.to_owned(), Role::Step)];
    out.extend(layout.state_columns().into_iter().map(|c| (c.to_owned(), Role::State)));
    out.extend(layout.action_columns().into_iter().map(|c| (c.to_owned(), Role::Action)));
    out.extend(layout.command_columns().into_iter().map(|c| (c.to_owned(), Role::Command)));
    out
}

/// The Arrow type each role has on disk.
pub(crate) fn data_type(role: Role) -> DataType {
    match role {
        Role::Episode => DataType::UInt64,
        Role::Step => DataType::UInt32,
        // f64 keeps the simulator's ground truth exactly; the views convert to f32 for models.
        Role::State | Role::Action | Role::Command => DataType::Float64,
    }
}

/// The Arrow schema of a shard. Actions and commands are nullable: they are null on an episode's
/// last row, which has a state but no action taken from it.
///
/// The schema's metadata holds the same `causarm.*` keys as the file's key-value metadata: the
/// Parquet writer embeds the Arrow schema in the footer (`ARROW:schema`), and pyarrow shows a
/// table's schema metadata (`pyarrow.parquet.read_table(f).schema.metadata`) from there only, not
/// from the key-value list. Arrow keeps metadata sorted by key, so the encoding is deterministic.
pub(crate) fn arrow_schema(meta: &DatasetMeta) -> Arc<Schema> {
    let fields: Vec<Field> = columns(&meta.layout)
        .into_iter()
        .map(|(name, role)| Field::new(name, data_type(role), matches!(role, Role::Action | Role::Command)))
        .collect();
    let metadata: BTreeMap<String, String> =
        meta.to_key_values().into_iter().map(|kv| (kv.key, kv.value.unwrap_or_default())).collect();
    Arc::new(Schema::new_with_metadata(fields, metadata))
}

/// The writer settings: every one fixed here, none defaulted from the environment, so equal input
/// gives equal bytes.
pub(crate) fn writer_properties(meta: &DatasetMeta) -> WriterProperties {
    let mut b = WriterProperties::builder()
        .set_writer_version(WriterVersion::PARQUET_1_0)
        // Level 1: simulated f64 mantissas are close to incompressible, and level 3 measured the
        // same size (212 bytes/row on an experiment-2 run) for a slower write.
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(1).expect("1 is a valid zstd level")))
        // parquet-rs's own string (no timestamp): readers such as Arrow C++ and DuckDB consult
        // `created_by` to decide whether to trust statistics, so a known writer name is kept.
        .set_created_by(DEFAULT_CREATED_BY.to_owned())
        .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
        .set_max_row_group_bytes(None)
        .set_write_batch_size(1024)
        .set_data_page_size_limit(1024 * 1024)
        .set_data_page_row_count_limit(20_000)
        .set_dictionary_page_size_limit(1024 * 1024)
        .set_statistics_enabled(EnabledStatistics::Page)
        .set_bloom_filter_enabled(false)
        .set_key_value_metadata(Some(meta.to_key_values()));
    // Continuous values hardly repeat: a dictionary would only grow to its size limit and be
    // dropped. Flags, colours and the integer columns repeat a lot and stay dictionary-encoded.
    for (name, role) in columns(&meta.layout) {
        let continuous = match role {
            Role::Episode | Role::Step => false,
            Role::State => !matches!(kind_of(&meta.layout.state, &name), Some(FeatureKind::Flag | FeatureKind::Colour)),
            Role::Action => {
                !matches!(kind_of(&meta.layout.action, &name), Some(FeatureKind::Flag | FeatureKind::Colour))
            }
            Role::Command => {
                !matches!(kind_of(&meta.layout.command, &name), Some(FeatureKind::Flag | FeatureKind::Colour))
            }
        };
        if continuous {
            let path = ColumnPath::from(name.as_str());
            b = b.set_column_dictionary_enabled(path.clone(), false).set_column_encoding(path, FLOAT_ENCODING);
        }
    }
    b.build()
}

/// Encoding of the continuous float columns: PLAIN, the one every Parquet reader (older DuckDB,
/// polars, pyarrow builds) decodes, rather than the smaller BYTE_STREAM_SPLIT.
const FLOAT_ENCODING: Encoding = Encoding::PLAIN;

fn kind_of(groups: &[causarm_layout::Group], column: &str) -> Option<FeatureKind> {
    groups.iter().find(|g| g.columns.iter().any(|c| c == column)).map(|g| g.kind)
}
