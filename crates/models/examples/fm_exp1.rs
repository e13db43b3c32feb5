//! Trains the forward model and the monolithic inverse model on experiment-1 data, holding out one
//! episode fold, and prints each head's test MAE in metres and radians with the wall time.
//!
//! ```text
//! cargo run --release -p causarm-models --example fm_exp1 -- /tmp/runs/experiment-1/quick-seed0/data
//!     [--epochs N] [--batch N] [--lr X] [--adamw WEIGHT_DECAY] [--trunk 128,128] [--head 64] [--im-epochs N] [--fold 0..5] [--thesis] [--no-im]
//! ```
//! `--thesis` trains the thesis's own FM (17 -> 30 -> [20], [20] tanh, Adam 1e-3, 60 epochs of 2048,
//! predicting s(t+1) directly) for comparison.

use causarm_dataset::Dataset;
use causarm_models::*;
use std::time::Instant;

fn list(s: &str) -> Vec<usize> {
    s.split(',').filter(|p| !p.is_empty()).map(|p| p.parse().expect("a list of widths, e.g. 128,128")).collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: fm_exp1 DATA_DIR [--epochs N] [--batch N] [--lr X] [--adamw WD] [--trunk W,W] [--head W] [--im-epochs N] [--fold K] [--thesis] [--no-im]")?;
    let mut fm = FmConfig::default();
    let mut train = TrainConfig::default();
    let mut im_epochs = None;
    let mut run_im = true;
    let mut fold = 0usize;
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--epochs" => train.epochs = value()?.parse()?,
            "--batch" => train.batch_size = value()?.parse()?,
            "--lr" => train.optimizer.learning_rate = value()?.parse()?,
            "--adamw" => train.optimizer = OptimizerConfig::adamw(train.optimizer.learning_rate, value()?.parse()?),
            "--trunk" => fm.trunk = list(&value()?),
            "--head" => fm.head = list(&value()?),
            "--im-epochs" => im_epochs = Some(value()?.parse()?),
            "--thesis" => {
                fm = FmConfig::thesis();
                train = TrainConfig::thesis_fm();
            }
            "--no-im" => run_im = false,
            "--fold" => fold = value()?.parse()?,
            other => return Err(format!("unknown flag {other}").into()),
        }
    }
    let started = Instant::now();
    let ds = Dataset::open(&dir)?;
    let data = ds.transitions()?;
    let folds = FoldSplit::five_by_episode(0).folds(&data)?;
    let (tr, te) = (data.select(&folds[fold].train), data.select(&folds[fold].test));
    println!(
        "data: {} transitions ({} train, {} test, fold {} of 5 by episode), loaded in {:.1} s; backend flex, {} threads",
        data.len(),
        tr.len(),
        te.len(),
        fold,
        started.elapsed().as_secs_f64(),
        cpu_threads()
    );

    let device = default_device();
    println!("FM: {fm:?}\n    {train:?}");
    let t = Instant::now();
    let every = (train.epochs / 10).max(1);
    let (model, report) = ForwardModel::train(&tr, &fm, &train, &device, &|e, loss| {
        if (e + 1) % every == 0 {
            println!("  epoch {:>4}  loss {loss:.3e}", e + 1);
        }
    })?;
    let wall = t.elapsed().as_secs_f64();
    let m = model.evaluate(&te)?;
    println!("FM trained in {wall:.1} s ({:.0} samples/s); test (held-out episodes):", report.samples_per_s);
    for g in &m.groups {
        println!("  {:<18} MAE {:.3e} {}   RMSE {:.3e} {}", g.group, g.mae, g.unit, g.rmse, g.unit);
    }
    println!("  thesis (5-fold CV): effector_position 2e-3 m, joints 1.2e-3 rad");
    let test_episodes: std::collections::BTreeSet<u64> = te.episode.iter().copied().collect();
    let trajs: Vec<_> = ds.trajectories()?.into_iter().filter(|t| test_episodes.contains(&t.episode)).collect();
    let sim = mental_simulation(&model, &trajs, 10, 10)?;
    for h in &sim.heads {
        println!(
            "  mental simulation {:<18} E(1) {:.2e}  E(5) {:.2e}  E(10) {:.2e} {} ({} windows)",
            h.group, h.mean[0], h.mean[4], h.mean[9], h.unit, sim.windows
        );
    }

    if run_im {
        let im = ImConfig::default();
        let im_train = TrainConfig { epochs: im_epochs.unwrap_or(train.epochs), ..train.clone() };
        println!("IM (monolithic): {im:?}, {} epochs", im_train.epochs);
        let t = Instant::now();
        let (imodel, _) = InverseModel::train(ImKind::Monolithic, &tr, &im, &im_train, &device, &|_, _| {})?;
        let wall = t.elapsed().as_secs_f64();
        let m = imodel.evaluate(&te)?;
        println!(
            "IM trained in {wall:.1} s; test MAE of a(t): {:.3e} rad (thesis: monolithic 1.2e-2 rad)",
            m.try_mae(causarm_layout::groups::JOINTS)?
        );
    }
    println!("total wall time {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}
