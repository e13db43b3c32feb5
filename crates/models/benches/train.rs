//! Training throughput of the models on the default backend (`cargo xtask bench train`).
//!
//! Three models, each on synthetic data of experiment 1's layout (19 inputs, heads of 8 and 3):
//! the forward model and the monolithic inverse model at this crate's default sizes (the quick
//! preset's), the thesis's FM, and the reference MLP `19 -> 256 -> 256 -> [8], [3]` at batch 256
//! with Adam, on which the design notes measured flex at ~1.0-1.2x PyTorch 2.15's CPU speed.
//! PyTorch is not installed here, so that ratio is quoted, not re-measured. Each figure is the best
//! of three timed one-epoch trainings (32,768 transitions, including normalisation and
//! initialisation) after a warm-up. `RAYON_NUM_THREADS` sets the thread count.

use causarm_dataset::{Matrix, Transitions};
use causarm_layout::Layout;
use causarm_models::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn data(n: usize) -> Transitions {
    let layout = Layout::experiment_1();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut m =
        |cols: usize| Matrix::new(n, cols, (0..n * cols).map(|_| rng.random_range(-1.0..1.0f32)).collect()).unwrap();
    let (states, actions, next_states) = (m(sd), m(ad), m(sd));
    Transitions {
        layout,
        states,
        actions,
        next_states,
        episode: (0..n as u64).map(|i| i / 1000).collect(),
        step: vec![0; n],
    }
}

/// Samples per second of one epoch, best of `reps` after a warm-up.
fn measure(name: &str, reps: usize, mut epoch: impl FnMut() -> TrainReport) -> f64 {
    epoch();
    let best = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let r = epoch();
            r.samples as f64 / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max);
    println!("{name:<58} {best:>12.0} samples/s");
    best
}

fn main() {
    let device = default_device();
    println!("causarm-models training throughput: backend flex, {} threads (RAYON_NUM_THREADS)", cpu_threads());
    let n = 32_768;
    let d = data(n);
    let quiet = |_: usize, _: f64| {};

    let fm = FmConfig::default();
    let train = TrainConfig { epochs: 1, ..TrainConfig::default() };
    let label = format!("FM {:?} heads {:?} batch {} (default)", fm.trunk, fm.head, train.batch_size);
    measure(&label, 3, || ForwardModel::train(&d, &fm, &train, &device, &quiet).unwrap().1);

    // Experiment 1 trains folds side by side, one thread each (`run_jobs`): the aggregate rate.
    let workers = cpu_threads();
    let label = format!("FM default, {workers} trainings side by side (run_jobs), total");
    measure(&label, 3, || {
        let reports =
            run_jobs(workers, workers, |_| ForwardModel::train(&d, &fm, &train, &device, &quiet).map(|r| r.1)).unwrap();
        TrainReport { samples: reports.iter().map(|r| r.samples).sum(), ..reports[0].clone() }
    });

    let im = ImConfig::default();
    let label = format!("IM monolithic {:?} batch {} (default)", im.hidden, train.batch_size);
    measure(&label, 3, || InverseModel::train(ImKind::Monolithic, &d, &im, &train, &device, &quiet).unwrap().1);

    let thesis = FmConfig::thesis();
    let t_train = TrainConfig { epochs: 1, ..TrainConfig::thesis_fm() };
    measure("FM thesis 19 -> 30 -> [20 -> 8], [20 -> 3] batch 2048", 3, || {
        ForwardModel::train(&d, &thesis, &t_train, &device, &quiet).unwrap().1
    });

    // A plain MLP, as the PyTorch baseline was: no bypass.
    let reference = FmConfig { trunk: vec![256, 256], head: vec![], linear_skip: false, ..FmConfig::default() };
    let r_train = TrainConfig {
        epochs: 1,
        batch_size: 256,
        optimizer: OptimizerConfig::adam(1e-3),
        schedule: LrSchedule::Constant,
        seed: 0,
    };
    let sps = measure("reference 19 -> 256 -> 256 -> [8], [3] batch 256 Adam", 3, || {
        ForwardModel::train(&d, &reference, &r_train, &device, &quiet).unwrap().1
    });
    println!(
        "reference model: {:.0} steps/s; PyTorch 2.15 CPU baseline (design notes, not re-measured): flex/PyTorch ~1.0-1.2x",
        sps / 256.0
    );
}
