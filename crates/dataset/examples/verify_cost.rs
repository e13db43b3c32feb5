//! What checking shards against the manifest costs, next to reading them.
//!
//! `cargo run --release -p causarm-dataset --example verify_cost -- DIR [REPEATS]` on a dataset
//! directory (e.g. `runs/experiment-1/quick-seed0/data`): times [`Dataset::open_unverified`] (sizes
//! only), [`Dataset::open`] (sizes and SHA-256) and loading every transition, best of REPEATS (5).

use causarm_dataset::Dataset;
use std::time::Instant;

fn best_of<T>(repeats: usize, mut f: impl FnMut() -> T) -> f64 {
    (0..repeats)
        .map(|_| {
            let t0 = Instant::now();
            std::hint::black_box(f());
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args().nth(1).ok_or("usage: verify_cost DIR [REPEATS]")?;
    let repeats = std::env::args().nth(2).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let ds = Dataset::open(&dir)?;
    let bytes: u64 = ds.shards().iter().map(|s| s.bytes).sum();
    let unverified = best_of(repeats, || Dataset::open_unverified(&dir).map(|_| ()));
    let verified = best_of(repeats, || Dataset::open(&dir).map(|_| ()));
    let load = best_of(repeats, || ds.transitions().map(|t| t.len()));
    let mb = bytes as f64 / 1e6;
    println!("{dir}: {} shards, {mb:.1} MB, {} rows", ds.shards().len(), ds.num_rows());
    println!("open_unverified (sizes)      {:8.4} s", unverified);
    println!("open (sizes + SHA-256)       {:8.4} s  {:7.0} MB/s", verified, mb / (verified - unverified));
    println!("transitions() (decode, f32)  {:8.4} s", load);
    println!("verification / loading       {:8.1} %", 100.0 * (verified - unverified) / load);
    Ok(())
}
