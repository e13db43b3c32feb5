//! Write and read throughput for an experiment-2-shaped dataset, and the file size per row.
//!
//! `cargo run --release -p causarm-dataset --example throughput [EPISODES] [ROWS_PER_EPISODE] [EPISODES_PER_SHARD] [KEEP_DIR]`
//! (defaults 1000 x 200 = 200k rows, 100 episodes per shard; with KEEP_DIR the dataset is written
//! there and kept, e.g. to open it from pandas, polars or DuckDB). The data imitate a babbling run:
//! joints random-walk under the actions, the effector follows them smoothly, the cube mostly rests.

use causarm_dataset::{DEFAULT_STD_FLOOR, DatasetMeta, DatasetWriter, Episode, ShardPlan};
use causarm_layout::Layout;
use std::time::Instant;

fn noise(i: u64) -> f64 {
    let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(77);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn episode(id: u64, rows: usize) -> Episode {
    let mut k = id * 1_000_000_007;
    let mut rnd = || {
        k += 1;
        noise(k)
    };
    let mut theta = [0.0f64; 7];
    let mut obj = [0.5 + 0.1 * rnd(), 0.1 * rnd(), 0.025, 0.0, 0.0, rnd()];
    let colour = [0.8, 0.1, 0.1];
    let mut magnet = 0.0;
    let (mut states, mut actions, mut commands) = (Vec::new(), Vec::new(), Vec::new());
    for t in 0..rows {
        let s1: f64 = theta.iter().map(|x| x.sin()).sum();
        let c1: f64 = theta.iter().map(|x| x.cos()).sum();
        states.extend_from_slice(&obj);
        states.extend_from_slice(&colour);
        states.extend_from_slice(&theta);
        states.extend_from_slice(&[
            0.1 * s1,
            0.1 * c1,
            0.5 + 0.05 * (s1 - c1),
            s1.sin(),
            c1.sin(),
            (s1 * c1).cos(),
            magnet,
        ]);
        if t + 1 < rows {
            let a: Vec<f64> = (0..7).map(|_| 0.05 * rnd()).collect();
            let sw = if rnd() > 0.95 {
                1.0
            } else if rnd() < -0.95 {
                -1.0
            } else {
                0.0
            };
            actions.extend_from_slice(&a);
            actions.push(sw);
            commands.extend_from_slice(&a);
            for (th, d) in theta.iter_mut().zip(&a) {
                *th += d * (1.0 + 0.01 * rnd());
            }
            if sw != 0.0 {
                magnet = if sw > 0.0 { 1.0 } else { 0.0 };
            }
            if magnet == 1.0 {
                obj[0] += 0.001 * rnd();
                obj[1] += 0.001 * rnd();
            }
        }
    }
    Episode { id, states, actions, commands }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize, d: u64| std::env::args().nth(i).map(|s| s.parse().expect("a number")).unwrap_or(d);
    let (n_eps, len, per_shard) = (arg(1, 1000), arg(2, 200) as usize, arg(3, 100));
    let layout = Layout::experiment_2();
    let eps: Vec<Episode> = (0..n_eps).map(|id| episode(id, len)).collect();
    let rows = n_eps * len as u64;
    let keep = std::env::args().nth(4).map(std::path::PathBuf::from);
    let dir =
        keep.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("causarm-throughput-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir);
    let meta = DatasetMeta { experiment: "experiment_2".into(), robot: "kuka_iiwa".into(), ..DatasetMeta::new(layout) };

    let t0 = Instant::now();
    let mut w = DatasetWriter::open(&dir, meta, ShardPlan::new(n_eps, per_shard)?)?;
    for shard in w.pending_shards() {
        let r = w.plan().episodes(shard);
        w.write_shard(shard, &eps[r.start as usize..r.end as usize])?;
    }
    let write_s = t0.elapsed().as_secs_f64();
    let ds = w.into_dataset()?;
    let bytes: u64 = ds.shards().iter().map(|s| s.bytes).sum();

    let t0 = Instant::now();
    let t = ds.transitions()?;
    let load_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let mut streamed = 0;
    for b in ds.transition_batches() {
        streamed += b?.len();
    }
    let stream_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let n_episodes = ds.episodes().try_fold(0, |n, e| e.map(|_| n + 1))?;
    let episodes_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let stats = ds.stats(DEFAULT_STD_FLOOR)?;
    let stats_s = t0.elapsed().as_secs_f64();
    assert_eq!((t.len(), streamed, n_episodes), (ds.num_transitions() as usize, t.len(), n_eps));
    assert_eq!(stats.state.count as usize, t.len());

    println!("{rows} rows ({n_eps} episodes x {len}), {} shards, {} columns", ds.shards().len(), 2 + 23 + 8 + 7);
    println!("write (incl. fsync)      {:8.3} s  {:>12.0} rows/s", write_s, rows as f64 / write_s);
    println!("read transitions (all)   {:8.3} s  {:>12.0} rows/s", load_s, rows as f64 / load_s);
    println!("read transition batches  {:8.3} s  {:>12.0} rows/s", stream_s, rows as f64 / stream_s);
    println!("read episodes (stream)   {:8.3} s  {:>12.0} rows/s", episodes_s, rows as f64 / episodes_s);
    println!("stats (stream, Welford)  {:8.3} s  {:>12.0} rows/s", stats_s, rows as f64 / stats_s);
    println!("size {} bytes = {:.1} bytes/row (raw f64: {} bytes/row)", bytes, bytes as f64 / rows as f64, 8 * 38 + 12);
    if keep.is_none() {
        std::fs::remove_dir_all(&dir)?;
    }
    Ok(())
}
