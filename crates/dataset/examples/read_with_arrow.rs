//! Reads a shard with the parquet crate's plain Arrow reader, not through causarm-dataset, to show
//! that other tools find the columns by name and the layout in the metadata.
//!
//! `cargo run -p causarm-dataset --example read_with_arrow [SHARD.parquet]`; without an argument
//! it first writes a small experiment-2 dataset to a temporary directory.

use causarm_dataset::{DatasetMeta, DatasetWriter, Episode, KEY_LAYOUT, ShardPlan};
use causarm_layout::Layout;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (path, cleanup) = match std::env::args().nth(1) {
        Some(p) => (PathBuf::from(p), None),
        None => {
            let dir = std::env::temp_dir().join(format!("causarm-read-with-arrow-{}", std::process::id()));
            let layout = Layout::experiment_2();
            let (sd, ad, cd) = (layout.state_dim(), layout.action_dim(), layout.command_dim());
            let meta = DatasetMeta { experiment: "experiment_2".into(), ..DatasetMeta::new(layout) };
            let mut w = DatasetWriter::open(&dir, meta, ShardPlan::new(2, 2)?)?;
            let eps: Vec<Episode> = (0..2)
                .map(|id| Episode {
                    id,
                    states: (0..4 * sd).map(|i| i as f64 * 0.01).collect(),
                    actions: vec![0.1; 3 * ad],
                    commands: vec![0.1; 3 * cd],
                })
                .collect();
            let info = w.write_shard(0, &eps)?;
            (dir.join(info.file), Some(dir))
        }
    };

    let builder = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path)?)?;
    let kv = builder.metadata().file_metadata().key_value_metadata().cloned().unwrap_or_default();
    for k in &kv {
        if k.key.starts_with("causarm.") && k.key != KEY_LAYOUT {
            println!("{} = {:?}", k.key, k.value.as_deref().unwrap_or(""));
        }
    }
    let json = kv.iter().find(|k| k.key == KEY_LAYOUT).and_then(|k| k.value.clone()).ok_or("no causarm.layout key")?;
    let layout = Layout::from_json(&json)?;
    let names: Vec<String> = builder.schema().fields().iter().map(|f| f.name().clone()).collect();
    println!("columns: {}", names.join(", "));
    for c in layout.state_columns().into_iter().chain(layout.action_columns()).chain(layout.command_columns()) {
        assert!(names.iter().any(|n| n == c), "layout column {c} not in the file");
    }
    let mut rows = 0;
    for batch in builder.build()? {
        let batch = batch?;
        rows += batch.num_rows();
        let ef_x = batch.column_by_name("ef_x").ok_or("no ef_x column")?;
        assert_eq!(ef_x.null_count(), 0);
    }
    println!("{rows} rows; layout has {} state groups, state_dim {}", layout.state.len(), layout.state_dim());
    if let Some(dir) = cleanup {
        std::fs::remove_dir_all(dir)?;
    }
    Ok(())
}
