//! `cargo xtask bench explain` (this part: `cargo bench -p causarm --bench explain_fm`): knowledge
//! extraction on the FM as experiment 2 trains it, on its own data, each beside the goal
//! on 2 cores: DeepSHAP of 200 held-out rows against 10,000 training rows (goal 10 s; the thesis:
//! 22 s on a desktop GPU), KernelSHAP of 200 rows against 100 background rows with shap's default
//! 2 M + 2048 = 2,110 coalitions (goal 60 s; the thesis: 40 min), and the interventional map of 200
//! states in the simulator (goal 10 s).
//!
//! It reads a finished experiment-2 run: `CAUSARM_BENCH_RUN`, else `runs/experiment-2/quick-seed0`
//! (what `cargo xtask experiment-2` writes); the FM is that run's fold-0 model, as knowledge
//! extraction uses it. Without such a run it says so and measures nothing.

use anyhow::{Context, Result, bail};
use causarm::config::{Experiment, ExperimentConfig};
use causarm::experiment2::{background, inputs};
use causarm::intervention::{capture_steps, draw_interventions, interventional_map, resimulate_all};
use causarm::shap::{deep_shap, kernel_shap};
use causarm_dataset::Dataset;
use causarm_explain::KernelOptions;
use causarm_models::{FoldSplit, ForwardModel, cpu_threads, default_device};
use std::path::PathBuf;
use std::time::Instant;

const ROWS: usize = 200;
const BACKGROUND: usize = 10_000;
const KERNEL_BACKGROUND: usize = 100;

fn load_average() -> String {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    text.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
}

/// CPU seconds this process has used (Linux `/proc/self/stat`, USER_HZ = 100).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th of them.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (field(11) + field(12)) / 100.0
}

/// Times `f`, printing its wall time beside the goal, its CPU time and the load average after it
/// (on a machine shared with other jobs, a high load explains a slow figure, and CPU time / threads
/// is about what the wall time would be on idle cores).
fn timed<T>(name: &str, goal_s: f64, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let (t, cpu) = (Instant::now(), cpu_seconds());
    let out = f()?;
    let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_seconds() - cpu);
    let verdict = if wall < goal_s { "meets" } else { "misses" };
    println!(
        "{name:<58} {wall:8.3} s (cpu {cpu:7.2} s) | goal < {goal_s:>4} s: {verdict} | load average after {}",
        load_average()
    );
    Ok(out)
}

fn main() -> Result<()> {
    let run = std::env::var_os("CAUSARM_BENCH_RUN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("runs/experiment-2/quick-seed0"));
    let ckpt = run.join("models/jobs/fm-fold0.ckpt");
    if !ckpt.exists() {
        println!(
            "explain_fm: no trained experiment-2 FM at {} (run `cargo xtask experiment-2`, or set CAUSARM_BENCH_RUN to a \
             run directory); nothing measured",
            ckpt.display()
        );
        return Ok(());
    }
    let text = std::fs::read_to_string(run.join("config.toml")).context("reading the run's config.toml")?;
    let ExperimentConfig::Two(config) = ExperimentConfig::from_toml(Experiment::Two, &text)? else {
        bail!("{} is not an experiment-2 run", run.display())
    };
    let data = Dataset::open(run.join("data"))?.transitions()?;
    let fold = FoldSplit::five_by_episode(config.seed).folds(&data)?.swap_remove(0);
    let fm = ForwardModel::load_for(&ckpt, &data.layout, &default_device())?;
    let export = fm.export_dense_chain();
    println!(
        "explain_fm bench: {} ({} transitions; fold 0: {} train, {} held out), FM trunk {:?} heads {:?} ({} parameters); \
         {} threads, load average at start {}",
        run.display(),
        data.len(),
        fold.train.len(),
        fold.test.len(),
        fm.config().trunk,
        fm.config().head,
        fm.flat_weights().len(),
        cpu_threads(),
        load_average()
    );
    let n = ROWS.min(fold.test.len());
    let rows: Vec<usize> = (0..n).map(|k| fold.test[k * fold.test.len() / n]).collect();
    let x = inputs(&data, &rows)?;
    let bg = background(&data, &fold.train, BACKGROUND.min(fold.train.len()), 0)?;

    let deep = timed(&format!("DeepSHAP {n} rows x {} background (thesis: 22 s, GPU)", bg.rows()), 10.0, || {
        deep_shap(&export, &x, &bg)
    })?;
    println!("  efficiency gap {:.1e}", deep.efficiency_gap());
    let bgk = bg.sample_rows(KERNEL_BACKGROUND, 0);
    let coalitions = 2 * x.cols() + 2048;
    let options = KernelOptions { n_samples: None, seed: 0 };
    let label =
        format!("KernelSHAP {n} rows x {KERNEL_BACKGROUND} background x {coalitions} coalitions (thesis: 40 min)");
    let kernel = timed(&label, 60.0, || kernel_shap(&export, &x, &bgk, &options))?;
    println!("  efficiency gap {:.1e}", kernel.efficiency_gap());

    let wanted: Vec<(u64, usize)> = rows.iter().map(|&i| (data.episode[i], data.step[i] as usize)).collect();
    let (steps, map) = timed(&format!("interventional map of {n} states (replay, draw, re-simulate)"), 10.0, || {
        let steps = capture_steps(&config.routine, config.seed, &wanted)?;
        let (_, lists) = draw_interventions(&data, &fold.train, &steps, config.models.explain.seed)?;
        let resimulated = resimulate_all(&config.routine, &steps, &lists)?;
        Ok((steps.len(), interventional_map(&data.layout, &resimulated)))
    })?;
    println!("  {steps} states, {} map cells", map.len());
    Ok(())
}
