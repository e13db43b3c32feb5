//! Shards checked against the manifest where they are used, and the layout in the Arrow schema.

mod common;

use causarm_dataset::*;
use causarm_layout::Layout;
use common::*;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::path::{Path, PathBuf};

/// An experiment's `data/` directory with 4 episodes in 2 shards; returns it and shard 1's path.
fn write_data(root: &Path) -> (PathBuf, PathBuf) {
    let dir = root.join("data");
    let layout = Layout::experiment_2();
    let eps = episodes(&layout, 0..4);
    let mut w = DatasetWriter::open(&dir, meta(layout), ShardPlan::new(4, 2).unwrap()).unwrap();
    for shard in w.pending_shards() {
        let r = w.plan().episodes(shard);
        w.write_shard(shard, &eps[r.start as usize..r.end as usize]).unwrap();
    }
    let shard = dir.join(shard_file_name(1));
    (dir, shard)
}

/// Asserts `err` refuses `shard` for `what`, naming the file and how to regenerate it.
fn assert_refused(err: &DatasetError, shard: &Path, what: &str) {
    let msg = err.to_string();
    assert!(matches!(err, DatasetError::ShardChanged { what: w, .. } if *w == what), "{msg}");
    assert_eq!(err.file(), Some(shard), "{msg}");
    assert!(msg.starts_with(&shard.display().to_string()), "{msg}");
    assert!(msg.contains(&format!("{what}: expected ")), "{msg}");
    assert!(msg.contains(&format!("delete {}", shard.display())), "{msg}");
    // `meta()` says experiment_2, and the directory is the experiment's `data/`.
    assert!(msg.contains("`cargo xtask experiment-2 --stage datagen`"), "{msg}");
}

#[test]
fn a_good_dataset_passes() {
    let tmp = temp_dir("verify-good");
    let (dir, _) = write_data(tmp.path());
    let ds = Dataset::open(&dir).unwrap();
    ds.verify_shards().unwrap();
    ds.verify().unwrap();
    assert_eq!(ds.transitions().unwrap().len() as u64, ds.num_transitions());
    assert_eq!(ds.trajectories().unwrap().len(), 4);
}

#[test]
fn four_bytes_overwritten_mid_file_are_refused_by_file_name() {
    let tmp = temp_dir("verify-overwritten");
    let (dir, shard) = write_data(tmp.path());
    let good = std::fs::read(&shard).unwrap();
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid..mid + 4].copy_from_slice(&[0xde, 0xad, 0xbe, 0xef]);
    assert_ne!(bad, good);
    std::fs::write(&shard, &bad).unwrap();

    let err = Dataset::open(&dir).unwrap_err();
    assert_refused(&err, &shard, "SHA-256");
    let listed = Manifest::load(&dir).unwrap().shards[1].sha256.clone();
    let DatasetError::ShardChanged { expected, found, .. } = &err else { unreachable!() };
    assert_eq!(expected, &listed);
    assert_ne!(found, &listed);
    assert_eq!(found.len(), 64);

    // A handle opened unverified reads the shard's size only; `verify` still refuses it.
    let ds = Dataset::open_unverified(&dir).unwrap();
    assert_refused(&ds.verify_shards().unwrap_err(), &shard, "SHA-256");
    assert_refused(&ds.verify().unwrap_err(), &shard, "SHA-256");
}

#[test]
fn a_truncated_or_missing_shard_is_refused_by_file_name() {
    let tmp = temp_dir("verify-truncated");
    let (dir, shard) = write_data(tmp.path());
    let good = std::fs::read(&shard).unwrap();
    std::fs::write(&shard, &good[..good.len() - 1]).unwrap();
    for err in [Dataset::open(&dir).unwrap_err(), Dataset::open_unverified(&dir).unwrap_err()] {
        assert_refused(&err, &shard, "size");
        let msg = err.to_string();
        assert!(msg.contains(&format!("expected {} bytes, found {} bytes", good.len(), good.len() - 1)), "{msg}");
    }
    std::fs::remove_file(&shard).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert_refused(&err, &shard, "size");
    assert!(err.to_string().contains("found no file"), "{err}");
}

#[test]
fn a_shard_changed_after_opening_is_caught_by_verify_shards() {
    let tmp = temp_dir("verify-later");
    let (dir, shard) = write_data(tmp.path());
    let ds = Dataset::open(&dir).unwrap();
    let mut bytes = std::fs::read(&shard).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&shard, &bytes).unwrap();
    assert_refused(&ds.verify_shards().unwrap_err(), &shard, "SHA-256");
}

#[test]
fn following_the_hint_regenerates_the_same_bytes() {
    let tmp = temp_dir("verify-regenerate");
    let (dir, shard) = write_data(tmp.path());
    let before = dir_bytes(&dir);
    let mut bytes = std::fs::read(&shard).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid..mid + 4].fill(0);
    std::fs::write(&shard, &bytes).unwrap();
    assert!(Dataset::open(&dir).is_err());

    // Delete the shard and rerun the generation: only the missing shard is redone.
    std::fs::remove_file(&shard).unwrap();
    let layout = Layout::experiment_2();
    let w = DatasetWriter::open(&dir, meta(layout.clone()), ShardPlan::new(4, 2).unwrap()).unwrap();
    assert_eq!(w.pending_shards(), vec![1]);
    drop(w);
    write_data(tmp.path());
    assert_eq!(dir_bytes(&dir), before);
    Dataset::open(&dir).unwrap().verify().unwrap();
}

#[test]
fn a_dataset_of_another_name_gets_a_generic_hint() {
    let tmp = temp_dir("verify-hint");
    let dir = tmp.path().join("data-mental");
    let layout = Layout::experiment_1();
    let m = DatasetMeta { experiment: "experiment_1".into(), ..DatasetMeta::new(layout.clone()) };
    let mut w = DatasetWriter::open(&dir, m, ShardPlan::new(1, 1).unwrap()).unwrap();
    w.write_shard(0, &episodes(&layout, 0..1)).unwrap();
    let shard = dir.join(shard_file_name(0));
    std::fs::write(&shard, b"").unwrap();
    let msg = Dataset::open(&dir).unwrap_err().to_string();
    assert!(msg.contains("`cargo xtask experiment-1`") && !msg.contains("--stage datagen"), "{msg}");
    assert!(msg.contains(&format!("or the whole directory {}", dir.display())), "{msg}");
}

/// The shard's footer key-values and what a reader sees as the Arrow schema's metadata.
fn footer_and_schema(
    shard: &Path,
) -> (Vec<parquet::file::metadata::KeyValue>, ParquetRecordBatchReaderBuilder<std::fs::File>) {
    let builder = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(shard).unwrap()).unwrap();
    let kv = builder.metadata().file_metadata().key_value_metadata().cloned().unwrap_or_default();
    (kv, builder)
}

#[test]
fn the_layout_is_in_the_arrow_schema_metadata_too() {
    let tmp = temp_dir("verify-schema-metadata");
    let (_, shard) = write_data(tmp.path());
    let m = meta(Layout::experiment_2());
    let (kv, builder) = footer_and_schema(&shard);

    // The footer's key-values are as before: the causarm keys in their fixed order, then the
    // Arrow writer's encoded schema.
    let keys: Vec<&str> = kv.iter().map(|k| k.key.as_str()).collect();
    assert_eq!(
        keys,
        [KEY_LAYOUT, KEY_EXPERIMENT, KEY_ROBOT, KEY_ROUTINE, KEY_SEED, KEY_CONFIG, KEY_VERSION, "ARROW:schema"]
    );
    assert_eq!(kv[..7], key_values(&m)[..]);

    // The arrow-rs reader's schema metadata holds the layout JSON.
    let md = builder.schema().metadata();
    assert_eq!(md.get(KEY_LAYOUT), Some(&m.layout.to_json()));

    // That reader merges the footer's key-values into the schema it shows; the Arrow schema the
    // writer embedded (`ARROW:schema`, what pyarrow reports as `schema.metadata`) must hold
    // every key on its own.
    let embedded: Vec<_> = kv.iter().filter(|k| k.key == "ARROW:schema").cloned().collect();
    let schema = parquet::arrow::parquet_to_arrow_schema(builder.parquet_schema(), Some(&embedded)).unwrap();
    for k in key_values(&m) {
        assert_eq!(schema.metadata().get(&k.key), k.value.as_ref(), "{}", k.key);
    }
    assert_eq!(schema.metadata().len(), 7);
    assert_eq!(Layout::from_json(&schema.metadata()[KEY_LAYOUT]).unwrap(), m.layout);

    // The dataset's own reader still reads (and checks) it.
    Dataset::open(tmp.path().join("data")).unwrap().verify().unwrap();
}
