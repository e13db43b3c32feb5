//! Small synthetic datasets and temporary directories for the tests.
#![allow(dead_code)]

use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_schema::{Field, Schema};
use causarm_dataset::{
    DatasetMeta, Episode, KEY_CONFIG, KEY_EXPERIMENT, KEY_LAYOUT, KEY_ROBOT, KEY_ROUTINE, KEY_SEED, KEY_VERSION,
};
use causarm_layout::Layout;
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::path::Path;
use std::sync::Arc;

/// A new, empty directory under the system temp dir, named after `tag`; removed on drop.
pub fn temp_dir(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-dataset-{tag}-")).tempdir().unwrap()
}

pub fn meta(layout: Layout) -> DatasetMeta {
    DatasetMeta {
        experiment: "experiment_2".into(),
        robot: "kuka_iiwa".into(),
        routine: "motor_babbling".into(),
        seed: 42,
        config: "[run]\nseed = 42\nepisodes = 6\n".into(),
        ..DatasetMeta::new(layout)
    }
}

/// A deterministic pseudo-random value in [-1, 1) from a counter (no RNG dependency).
pub fn noise(i: u64) -> f64 {
    let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x1234_5678);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Episode `id` with `rows` states: values that identify (episode, step, column), so any mix-up
/// shows, with awkward floats (-0.0, subnormals, huge) sprinkled in.
pub fn episode(layout: &Layout, id: u64, rows: usize) -> Episode {
    let (sd, ad, cd) = (layout.state_dim(), layout.action_dim(), layout.command_dim());
    let v = |part: u64, t: usize, c: usize| -> f64 {
        let k = id * 1_000_003 + part * 100_003 + t as u64 * 101 + c as u64;
        match k % 97 {
            0 => -0.0,
            1 => f64::MIN_POSITIVE / 3.0,
            2 => 1.0e300,
            _ => noise(k) * 3.0,
        }
    };
    Episode {
        id,
        states: (0..rows * sd).map(|i| v(0, i / sd, i % sd)).collect(),
        actions: (0..(rows - 1) * ad).map(|i| v(1, i / ad, i % ad)).collect(),
        commands: (0..(rows - 1) * cd).map(|i| v(2, i / cd, i % cd)).collect(),
    }
}

/// Episodes `ids` with lengths that vary (`5 + 7 * id % 11` rows).
pub fn episodes(layout: &Layout, ids: std::ops::Range<u64>) -> Vec<Episode> {
    ids.map(|id| episode(layout, id, 5 + (7 * id as usize) % 11)).collect()
}

/// The metadata key-values a shard carries.
pub fn key_values(meta: &DatasetMeta) -> Vec<KeyValue> {
    [
        (KEY_LAYOUT, meta.layout.to_json()),
        (KEY_EXPERIMENT, meta.experiment.clone()),
        (KEY_ROBOT, meta.robot.clone()),
        (KEY_ROUTINE, meta.routine.clone()),
        (KEY_SEED, meta.seed.to_string()),
        (KEY_CONFIG, meta.config.clone()),
        (KEY_VERSION, meta.version.clone()),
    ]
    .into_iter()
    .map(|(k, v)| KeyValue::new(k.to_owned(), v))
    .collect()
}

/// The columns of `episodes` as this crate would write them (by name), for files built by hand.
pub fn raw_columns(layout: &Layout, episodes: &[Episode]) -> Vec<(String, ArrayRef)> {
    let (sd, ad, cd) = (layout.state_dim(), layout.action_dim(), layout.command_dim());
    let mut ep = Vec::new();
    let mut step = Vec::new();
    let mut states = vec![Vec::new(); sd];
    let mut actions = vec![Vec::new(); ad];
    let mut commands = vec![Vec::new(); cd];
    for e in episodes {
        let rows = e.states.len() / sd;
        for t in 0..rows {
            ep.push(e.id);
            step.push(t as u32);
            for (c, col) in states.iter_mut().enumerate() {
                col.push(e.states[t * sd + c]);
            }
            for (c, col) in actions.iter_mut().enumerate() {
                col.push((t + 1 < rows).then(|| e.actions[t * ad + c]));
            }
            for (c, col) in commands.iter_mut().enumerate() {
                col.push((t + 1 < rows).then(|| e.commands[t * cd + c]));
            }
        }
    }
    let mut out: Vec<(String, ArrayRef)> =
        vec![("episode".into(), Arc::new(UInt64Array::from(ep))), ("step".into(), Arc::new(UInt32Array::from(step)))];
    let f = |v: Vec<f64>| -> ArrayRef { Arc::new(Float64Array::from(v)) };
    let o = |v: Vec<Option<f64>>| -> ArrayRef { Arc::new(Float64Array::from(v)) };
    out.extend(layout.state_columns().into_iter().zip(states).map(|(n, v)| (n.to_owned(), f(v))));
    out.extend(layout.action_columns().into_iter().zip(actions).map(|(n, v)| (n.to_owned(), o(v))));
    out.extend(layout.command_columns().into_iter().zip(commands).map(|(n, v)| (n.to_owned(), o(v))));
    out
}

/// Writes a Parquet file by hand (plain parquet/arrow, not this crate's writer).
pub fn write_raw(path: &Path, meta: &DatasetMeta, columns: Vec<(String, ArrayRef)>) {
    let fields: Vec<Field> = columns.iter().map(|(n, a)| Field::new(n, a.data_type().clone(), true)).collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), columns.into_iter().map(|(_, a)| a).collect()).unwrap();
    let props = WriterProperties::builder().set_key_value_metadata(Some(key_values(meta))).build();
    let mut w = ArrowWriter::try_new(std::fs::File::create(path).unwrap(), schema, Some(props)).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
}

/// Every file in a directory with its bytes, sorted by name.
pub fn dir_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name().into_string().unwrap(), std::fs::read(e.path()).unwrap())
        })
        .collect();
    out.sort();
    out
}
