//! Training throughput of the trajectory model (`cargo xtask bench train`, after `train`).
//!
//! Table 5.5's variants #4 (LSTM 2 x 200) and #8 (GRU 2 x 200) on synthetic episodes of
//! experiment 3's layout (26 state columns: inputs `[s(0), s(T)]` of 52, `L = 40`), batch 64,
//! Adam: the whole [`TrajectoryModel::train`] epoch (forward, backward and the Adam step of the
//! recurrent stack, the time-distributed dense layer and the eight heads), in sequences per
//! second, best of three one-epoch trainings of 512 sequences after a warm-up. Then the FM/IM-aided
//! training (Alg. 4.2): its epochs after the first run L_TM^(II) through a frozen FM and
//! monolithic IM of this crate's default sizes (40 IM and 40 FM steps per batch, backpropagated),
//! timed per epoch from the progress callback, and its cost beside the L_TM^(I) epoch above.
//! Then the recurrent stacks alone (forward and backward of one batch): the first layer's input
//! product once per sequence (`forward_repeated`, what the trajectory model runs) beside the
//! input repeated into a sequence and multiplied at every step. Last, PyTorch's `nn.LSTM` /
//! `nn.GRU` in the same network and training on the same shape (`benches/torch_tm.py`), when a
//! Python with torch is found: `CAUSARM_TORCH_PYTHON`, else `target/torch-venv/bin/python`
//! (`python3 -m venv target/torch-venv && target/torch-venv/bin/pip install torch`); skipped,
//! saying so, otherwise. `RAYON_NUM_THREADS` sets the thread count (PyTorch's too).

use burn::tensor::{Device, Tensor, TensorData};
use causarm_dataset::{Matrix, Trajectory, Transitions};
use causarm_layout::Layout;
use causarm_models::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const SEQUENCES: usize = 512;
const BATCH: usize = 64;
const STEPS: usize = 40;

/// `n` random episodes of 20 to 40 steps of experiment 3's layout.
fn episodes(layout: &Layout, n: usize) -> Vec<Trajectory> {
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    (0..n)
        .map(|e| {
            let t = rng.random_range(20..=40usize);
            let states = (0..(t + 1) * sd).map(|_| rng.random_range(-1.0..1.0f32)).collect();
            let actions = (0..t * ad).map(|_| rng.random_range(-0.1..0.1f32)).collect();
            Trajectory {
                episode: e as u64,
                states: Matrix::new(t + 1, sd, states).unwrap(),
                actions: Matrix::new(t, ad, actions).unwrap(),
            }
        })
        .collect()
}

/// Random transitions of `layout` to give the FM and IM their shapes and normalisation.
fn transitions(layout: &Layout, n: usize) -> Transitions {
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut m = |c: usize| Matrix::new(n, c, (0..n * c).map(|_| rng.random_range(-1.0..1.0f32)).collect()).unwrap();
    let (states, actions, next_states) = (m(sd), m(ad), m(sd));
    Transitions {
        layout: layout.clone(),
        states,
        actions,
        next_states,
        episode: (0..n as u64).collect(),
        step: vec![0; n],
    }
}

fn train_config(epochs: usize) -> TrainConfig {
    TrainConfig { epochs, batch_size: BATCH, ..TrainConfig::thesis_tm() }
}

/// The duration of each epoch of a training, from its progress callback.
fn epoch_seconds(run: impl FnOnce(&dyn Fn(usize, f64))) -> Vec<f64> {
    let marks = RefCell::new(vec![Instant::now()]);
    run(&|_, _| marks.borrow_mut().push(Instant::now()));
    let marks = marks.into_inner();
    marks.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect()
}

fn main() {
    let layout = Layout::experiment_3();
    let device = default_device();
    let data = TrajectorySet::from_trajectories(&layout, &episodes(&layout, SEQUENCES), 40).unwrap();
    println!(
        "causarm-models trajectory model: backend flex, {} threads; L = 40, input {}, batch {BATCH}, {SEQUENCES} \
         sequences",
        cpu_threads(),
        2 * layout.state_dim()
    );
    let variants = [4, 8].map(|n| (n, TmConfig::variant(n).unwrap()));
    let mut plain = Vec::new();
    for (n, config) in &variants {
        let name =
            format!("TM #{n} {} {} x {}, L_TM^(I), fwd + bwd + Adam", config.cell.name(), config.layers, config.units);
        let mut best = 0.0f64;
        for round in 0..4 {
            let t = Instant::now();
            TrajectoryModel::train(&data, config, &train_config(1), &device, &|_, _| {}).unwrap();
            if round > 0 {
                best = best.max(SEQUENCES as f64 / t.elapsed().as_secs_f64());
            }
        }
        println!("{name:<58} {best:>12.0} sequences/s  {:>7.1} ms/step", 1e3 * BATCH as f64 / best);
        plain.push(best);
    }

    // The aided loss: a frozen FM and IM of the default sizes, trained for one epoch (their
    // weights do not change the cost).
    let tr = transitions(&layout, 2048);
    let quick = TrainConfig { epochs: 1, ..TrainConfig::default() };
    let (fm, _) = ForwardModel::train(&tr, &FmConfig::default(), &quick, &device, &|_, _| {}).unwrap();
    let (im, _) =
        InverseModel::train(ImKind::Monolithic, &tr, &ImConfig::default(), &quick, &device, &|_, _| {}).unwrap();
    println!();
    println!("FM/IM-aided training (Alg. 4.2): epoch 1 L_TM^(I), then L_TM^(II) through FM 128-128 and IM 128-128");
    for ((n, config), &plain) in variants.iter().zip(&plain) {
        // Epochs 1 (L_TM^(I), with the set-up), 2 and 3 (L_TM^(II)); the best of the two aided
        // epochs.
        let secs = epoch_seconds(|progress| {
            TrajectoryModel::train_aided(&data, config, &train_config(3), &fm, &im, &device, progress).unwrap();
        });
        let aided = secs[1].min(secs[2]);
        let name =
            format!("TM #{n} {} {} x {}, L_TM^(II), fwd + bwd + Adam", config.cell.name(), config.layers, config.units);
        let per_s = SEQUENCES as f64 / aided;
        println!(
            "{name:<58} {per_s:>12.0} sequences/s  {:>7.1} ms/step  {:>5.2}x the time of an L_TM^(I) epoch",
            1e3 * BATCH as f64 / per_s,
            plain / per_s
        );
    }

    println!();
    stacks_alone(&variants, 2 * layout.state_dim());
    println!();
    against_pytorch(&layout, &variants, &plain);
}

/// Best of `rounds` timings (after one warm-up) of `f`, in seconds.
fn best_seconds(rounds: usize, mut f: impl FnMut()) -> f64 {
    f();
    (0..rounds)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// One batch through each variant's recurrent stack, forward and backward (the gradient of the
/// outputs' sum): the input once per sequence against the input repeated into a sequence.
fn stacks_alone(variants: &[(usize, TmConfig)], inputs: usize) {
    println!("The recurrent stack alone, one batch of {BATCH} x L = {STEPS}, forward + backward:");
    let ad = Device::flex().autodiff();
    let x: Vec<f32> = {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        (0..BATCH * inputs).map(|_| rng.random_range(-1.0..1.0f32)).collect()
    };
    let xt = || Tensor::<2>::from_data(TensorData::new(x.clone(), [BATCH, inputs]), &ad);
    for (n, config) in variants {
        let rc = RecurrentConfig::new(inputs, config.units, config.layers);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (once, each) = match config.cell {
            RecurrentCell::Lstm => {
                let m = rc.init_lstm(&mut rng, &ad).unwrap();
                (
                    best_seconds(5, || drop(m.forward_repeated(xt(), STEPS, None).0.sum().backward())),
                    best_seconds(5, || {
                        let seq = xt().unsqueeze_dim::<3>(1).repeat_dim(1, STEPS);
                        drop(m.forward(seq, None).0.sum().backward())
                    }),
                )
            }
            RecurrentCell::Gru => {
                let m = rc.init_gru(&mut rng, &ad).unwrap();
                (
                    best_seconds(5, || drop(m.forward_repeated(xt(), STEPS, None).0.sum().backward())),
                    best_seconds(5, || {
                        let seq = xt().unsqueeze_dim::<3>(1).repeat_dim(1, STEPS);
                        drop(m.forward(seq, None).0.sum().backward())
                    }),
                )
            }
        };
        let name = format!("TM #{n} {} {} x {}", config.cell.name(), config.layers, config.units);
        println!(
            "{name:<24} input once per sequence {:>7.2} ms, at every step {:>7.2} ms: {:>5.2}x faster",
            1e3 * once,
            1e3 * each,
            each / once
        );
    }
}

/// The Python with torch that the PyTorch baseline runs on, if there is one.
fn torch_python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let candidate = std::env::var_os("CAUSARM_TORCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/torch-venv/bin/python"));
    let ok = Command::new(&candidate).args(["-c", "import torch"]).output().is_ok_and(|o| o.status.success());
    ok.then_some(candidate)
}

/// PyTorch's training epoch of the same network on the same shape, beside ours.
fn against_pytorch(layout: &Layout, variants: &[(usize, TmConfig)], ours: &[f64]) {
    let Some(python) = torch_python() else {
        println!(
            "PyTorch baseline SKIPPED: no Python with torch (set CAUSARM_TORCH_PYTHON, or `python3 -m venv \
             target/torch-venv && target/torch-venv/bin/pip install torch`)"
        );
        return;
    };
    let threads = cpu_threads();
    println!("PyTorch (torch.nn.LSTM / GRU, {threads} threads) on the same network, data shape and training:");
    let heads: Vec<String> = layout.state.iter().map(|g| g.columns.len().to_string()).collect();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/torch_tm.py");
    for ((n, config), &ours) in variants.iter().zip(ours) {
        let out = Command::new(&python)
            .arg(&script)
            .args(["--cell", config.cell.name().to_lowercase().as_str()])
            .args(["--inputs", &(2 * layout.state_dim()).to_string()])
            .args(["--units", &config.units.to_string(), "--layers", &config.layers.to_string()])
            .args(["--heads", &heads.join(","), "--head-hidden", &config.head[0].to_string()])
            .args(["--steps", &STEPS.to_string(), "--batch", &BATCH.to_string()])
            .args(["--sequences", &SEQUENCES.to_string(), "--threads", &threads.to_string()])
            .output()
            .expect("the PyTorch baseline runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let Some(theirs) = stdout.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()) else {
            println!("TM #{n}: the PyTorch baseline failed: {}", String::from_utf8_lossy(&out.stderr).trim());
            continue;
        };
        let name =
            format!("TM #{n} {} {} x {}, L_TM^(I), fwd + bwd + Adam", config.cell.name(), config.layers, config.units);
        println!("{name:<58} {theirs:>12.0} sequences/s in PyTorch; ours {:>5.2}x PyTorch's rate", ours / theirs);
    }
}
