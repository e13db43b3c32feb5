//! Training throughput of the models on the default backend (`cargo xtask bench train`).
//!
//! Three models, each on synthetic data of experiment 1's layout (19 inputs, heads of 8 and 3):
//! the forward model and the monolithic inverse model at this crate's default sizes (the quick
//! preset's), the thesis's FM, and the reference MLP `19 -> 256 -> 256 -> [8], [3]` at batch 256
//! with Adam. Each figure is the best of three timed one-epoch trainings (32,768 transitions,
//! including normalisation and initialisation) after a warm-up. The FM and IM at their default
//! sizes are timed as one training on one thread and on two (`with_threads`), interleaved.
//! `RAYON_NUM_THREADS` sets the thread count of the other rows. Arguments after `--`:
//! `recurrent` (the recurrent stacks only), `fmim` (the FM / IM rows only), `threads` (one
//! training's epoch from the main thread on the global pool and inside pools of one and two
//! threads: rate, CPU time, context switches), `profile lstm|gru|mlp` (our 2 x 200 stack or the
//! reference MLP alone, for a profiler; the stacks with their CPU time split into forward,
//! backward and the rest).
//!
//! Then (issue 11) the reference MLP in a plain Burn loop with each tanh of
//! `causarm_models::activation` (Burn's, the sigmoid form, the fused exact one, the fused
//! approximation), interleaved round by round; and the recurrent stacks of the trajectory model
//! (LSTM 1 x 100, LSTM 2 x 200, GRU 2 x 200; sequence 40, batch 64, input 52; forward, backward
//! and an Adam step) with this crate's fused layers beside Burn's own `nn::Lstm` / `nn::Gru`
//! stacked, interleaved, best of five rounds, and their ratio. PyTorch is not part of the
//! project; issue 11's note gives its figures on the same shapes.

use burn::module::Module;
use burn::nn::{GruConfig, Linear, LinearConfig, LstmConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Tensor, TensorData};
use causarm_dataset::{Matrix, Transitions};
use causarm_layout::Layout;
use causarm_models::activation::{fast_tanh, fused_tanh, sigmoid_tanh};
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

/// Samples per second of one epoch trained in a rayon pool of one thread and in one of two
/// (the training runs on a worker of the pool), interleaved: best of `reps` rounds after a
/// warm-up; and the ratio.
fn measure_threads(name: &str, reps: usize, epoch: impl Fn() -> TrainReport + Sync) {
    let mut best = [0.0f64; 2];
    for round in 0..=reps {
        for (threads, b) in [1, 2].into_iter().zip(best.iter_mut()) {
            let sps = with_threads(threads, || {
                let t = Instant::now();
                let r = epoch();
                r.samples as f64 / t.elapsed().as_secs_f64()
            });
            if round > 0 {
                *b = b.max(sps);
            }
        }
    }
    println!("{name:<58} {:>12.0} samples/s on 1 thread, {:>8.0} on 2 ({:.2}x)", best[0], best[1], best[1] / best[0]);
}

/// The FM and the monolithic IM at their default sizes, each on one thread and on two.
fn fm_im(d: &Transitions, device: &Device) {
    let quiet = |_: usize, _: f64| {};
    let train = TrainConfig { epochs: 1, ..TrainConfig::default() };
    let (fm, im) = (FmConfig::default(), ImConfig::default());
    let label = format!("FM {:?} heads {:?} batch {} (default)", fm.trunk, fm.head, train.batch_size);
    measure_threads(&label, 3, || ForwardModel::train(d, &fm, &train, device, &quiet).unwrap().1);
    let label = format!("IM monolithic {:?} batch {} (default)", im.hidden, train.batch_size);
    measure_threads(&label, 3, || InverseModel::train(ImKind::Monolithic, d, &im, &train, device, &quiet).unwrap().1);
}

fn main() {
    // `cargo bench --bench train -- recurrent`: the recurrent stacks only; `-- profile <lstm|gru>`:
    // our 2 x 200 stack alone for a while (for `perf`).
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    if args.first().map(String::as_str) == Some("recurrent") {
        recurrent();
        return;
    }
    if args.first().map(String::as_str) == Some("fmim") {
        fm_im(&data(32_768), &default_device());
        return;
    }
    if args.first().map(String::as_str) == Some("threads") {
        threads();
        return;
    }
    if args.first().map(String::as_str) == Some("profile") {
        profile(args.get(1).map(String::as_str).unwrap_or("lstm"));
        return;
    }
    let device = default_device();
    println!("causarm-models training throughput: backend flex, {} threads (RAYON_NUM_THREADS)", cpu_threads());
    let n = 32_768;
    let d = data(n);
    let quiet = |_: usize, _: f64| {};

    fm_im(&d, &device);
    let fm = FmConfig::default();
    let train = TrainConfig { epochs: 1, ..TrainConfig::default() };

    // Experiment 1 trains folds side by side, one thread each (`run_jobs`): the aggregate rate.
    let workers = cpu_threads();
    let label = format!("FM default, {workers} trainings side by side (run_jobs), total");
    measure(&label, 3, || {
        let reports =
            run_jobs(workers, workers, |_| ForwardModel::train(&d, &fm, &train, &device, &quiet).map(|r| r.1)).unwrap();
        TrainReport { samples: reports.iter().map(|r| r.samples).sum(), ..reports[0].clone() }
    });

    let thesis = FmConfig::thesis();
    let t_train = TrainConfig { epochs: 1, ..TrainConfig::thesis_fm() };
    measure("FM thesis 19 -> 30 -> [20 -> 8], [20 -> 3] batch 2048", 3, || {
        ForwardModel::train(&d, &thesis, &t_train, &device, &quiet).unwrap().1
    });

    let (reference, r_train) = reference_mlp();
    let sps = measure("reference 19 -> 256 -> 256 -> [8], [3] batch 256 Adam", 3, || {
        ForwardModel::train(&d, &reference, &r_train, &device, &quiet).unwrap().1
    });
    println!("reference model: {:.0} steps/s", sps / 256.0);

    tanh_variants();
    recurrent();
}

/// The reference MLP `19 -> 256 -> 256 -> [8], [3]` as an FM config (a plain MLP, as the PyTorch
/// baseline: no bypass) and one epoch of batch 256, Adam 1e-3.
fn reference_mlp() -> (FmConfig, TrainConfig) {
    let reference = FmConfig { trunk: vec![256, 256], head: vec![], linear_skip: false, ..FmConfig::default() };
    let train = TrainConfig {
        epochs: 1,
        batch_size: 256,
        optimizer: OptimizerConfig::adam(1e-3),
        schedule: LrSchedule::Constant,
        seed: 0,
        early_stopping: None,
    };
    (reference, train)
}

// --- Issue 11: the reference MLP's tanh -------------------------------------------------------

/// The reference MLP in a plain Burn loop: trunk 19 -> 256 -> 256, heads [8], [3].
#[derive(Module, Debug)]
struct Mlp {
    trunk: Vec<Linear>,
    heads: Vec<Linear>,
}

type Act = fn(Tensor<2>) -> Tensor<2>;

fn mlp_epoch(act: Act, x: &[f32], y: &[Vec<f32>], device: &Device) -> f64 {
    let (n, din, batch) = (x.len() / 19, 19, 256);
    let ad = device.clone().autodiff();
    let lin = |i, o| LinearConfig::new(i, o).init(&ad);
    let mut net = Mlp { trunk: vec![lin(19, 256), lin(256, 256)], heads: vec![lin(256, 8), lin(256, 3)] };
    let mut optim = AdamConfig::new().init();
    let t = Instant::now();
    for s in (0..n).step_by(batch) {
        let b = batch.min(n - s);
        let mut h = Tensor::<2>::from_data(TensorData::new(x[s * din..(s + b) * din].to_vec(), [b, din]), &ad);
        for l in &net.trunk {
            h = act(l.forward(h));
        }
        let mut loss: Option<Tensor<1>> = None;
        for (head, yv) in net.heads.iter().zip(y) {
            let k = yv.len() / n;
            let target = Tensor::<2>::from_data(TensorData::new(yv[s * k..(s + b) * k].to_vec(), [b, k]), &ad);
            let d = head.forward(h.clone()) - target;
            let mse = (d.clone() * d).mean();
            loss = Some(match loss {
                None => mse,
                Some(l) => l + mse,
            });
        }
        let loss = loss.expect("two heads").div_scalar(2.0);
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-3, net, grads);
    }
    n as f64 / t.elapsed().as_secs_f64()
}

fn tanh_variants() {
    let device = default_device();
    let n = 32_768;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut m = |k: usize| (0..n * k).map(|_| rng.random_range(-1.0..1.0f32)).collect::<Vec<f32>>();
    let x = m(19);
    let y = vec![m(8), m(3)];
    let variants: [(&str, Act); 5] = [
        ("relu (for scale)", burn::tensor::activation::relu),
        ("Burn's tanh", |x| x.tanh()),
        ("sigmoid_tanh: 2 sigmoid(2x) - 1", sigmoid_tanh),
        ("fused_tanh: exact, fused fwd + bwd, threaded", fused_tanh),
        ("fast_tanh: rational approx., fused, SIMD, threaded", fast_tanh),
    ];
    println!();
    println!("reference MLP in a plain Burn loop, batch 256, Adam, one epoch of {n}; best of 3 interleaved rounds");
    // Warm-up: an eighth of an epoch each.
    let small = [y[0][..8 * 4096].to_vec(), y[1][..3 * 4096].to_vec()];
    for v in &variants {
        mlp_epoch(v.1, &x[..19 * 4096], &small, &device);
    }
    let mut best = [0.0f64; 5];
    for _ in 0..3 {
        for (v, b) in variants.iter().zip(best.iter_mut()) {
            *b = b.max(mlp_epoch(v.1, &x, &y, &device));
        }
    }
    for (v, b) in variants.iter().zip(best) {
        println!("  {:<58} {b:>12.0} samples/s  {:>5.2}x Burn's tanh", v.0, b / best[1]);
    }
}

// --- Issue 11: recurrent stacks ---------------------------------------------------------------

const SEQ: usize = 40;
const BATCH: usize = 64;
const INPUT: usize = 52;
/// Interleaved rounds of the recurrent rows (the best is kept).
const ROUNDS: usize = 5;

/// Milliseconds of one training step (forward, MSE to a target, backward, Adam), best over
/// `rounds` rounds of `steps` steps; `model` is trained in place.
struct StepTimer<M: Module> {
    model: Option<M>,
    optim: ModuleOptimizer,
    best_ms: f64,
}

impl<M: Module> StepTimer<M> {
    fn new(model: M) -> Self {
        StepTimer { model: Some(model), optim: AdamConfig::new().init(), best_ms: f64::INFINITY }
    }

    fn run(&mut self, steps: usize, x: &Tensor<3>, target: &Tensor<3>, forward: impl Fn(&M, Tensor<3>) -> Tensor<3>) {
        let t = Instant::now();
        for _ in 0..steps {
            let model = self.model.take().expect("a model");
            let d = forward(&model, x.clone()) - target.clone();
            let loss = (d.clone() * d).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            self.model = Some(self.optim.step(1e-3, model, grads));
        }
        self.best_ms = self.best_ms.min(t.elapsed().as_secs_f64() * 1e3 / steps as f64);
    }
}

/// Best ms per step of two models trained side by side: a warm-up step each, then [`ROUNDS`] rounds
/// of `steps.0` steps of the first and `steps.1` of the second.
fn interleaved<A: Module, B: Module>(
    a: (A, impl Fn(&A, Tensor<3>) -> Tensor<3> + Copy),
    b: (B, impl Fn(&B, Tensor<3>) -> Tensor<3> + Copy),
    steps: (usize, usize),
    x: &Tensor<3>,
    target: &Tensor<3>,
) -> (f64, f64) {
    let (mut ta, mut tb) = (StepTimer::new(a.0), StepTimer::new(b.0));
    ta.run(1, x, target, a.1);
    tb.run(1, x, target, b.1);
    (ta.best_ms, tb.best_ms) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..ROUNDS {
        ta.run(steps.0, x, target, a.1);
        tb.run(steps.1, x, target, b.1);
    }
    (ta.best_ms, tb.best_ms)
}

/// A random input `[BATCH, SEQ, INPUT]` and target `[BATCH, SEQ, hidden]`.
fn sequences(rng: &mut ChaCha8Rng, hidden: usize, device: &Device) -> (Tensor<3>, Tensor<3>) {
    let mut draw = |features: usize, scale: f32| {
        let v: Vec<f32> = (0..BATCH * SEQ * features).map(|_| rng.random_range(-scale..scale)).collect();
        Tensor::<3>::from_data(TensorData::new(v, [BATCH, SEQ, features]), device)
    };
    (draw(INPUT, 1.0), draw(hidden, 0.5))
}

fn recurrent() {
    let device = default_device();
    let ad = device.clone().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    println!();
    println!(
        "recurrent stacks, sequence {SEQ}, batch {BATCH}, input {INPUT}: forward + backward + Adam, ms per step (best of {ROUNDS} interleaved rounds)"
    );
    for (cell, layers, hidden) in [("LSTM", 1, 100), ("LSTM", 2, 200), ("GRU", 2, 200)] {
        let (x, target) = sequences(&mut rng, hidden, &ad);
        let config = RecurrentConfig::new(INPUT, hidden, layers);
        let sizes = |l: usize| if l == 0 { INPUT } else { hidden };
        // Steps per round: Burn's layers are several times slower.
        let (ours_steps, burn_steps) = if hidden >= 200 { (6, 2) } else { (20, 5) };
        let steps = (ours_steps, burn_steps);
        let (ours, burn) = if cell == "LSTM" {
            interleaved(
                (config.init_lstm(&mut rng, &ad).expect("a valid config"), |m: &Lstm, x| m.forward(x, None).0),
                (
                    (0..layers).map(|l| LstmConfig::new(sizes(l), hidden, true).init(&ad)).collect::<Vec<_>>(),
                    |m: &Vec<burn::nn::Lstm>, x| m.iter().fold(x, |x, l| l.forward(x, None).0),
                ),
                steps,
                &x,
                &target,
            )
        } else {
            interleaved(
                (config.init_gru(&mut rng, &ad).expect("a valid config"), |m: &Gru, x| m.forward(x, None).0),
                (
                    (0..layers).map(|l| GruConfig::new(sizes(l), hidden, true).init(&ad)).collect::<Vec<_>>(),
                    |m: &Vec<burn::nn::Gru>, x| m.iter().fold(x, |x, l| l.forward(x, None)),
                ),
                steps,
                &x,
                &target,
            )
        };
        println!(
            "  {cell} {layers} x {hidden:<4} ours {ours:>8.1} ms   Burn nn::{} {burn:>8.1} ms   {:>5.1}x",
            if cell == "LSTM" { "Lstm" } else { "Gru " },
            burn / ours
        );
    }
}

/// Our 2 x 200 stack (`lstm` or `gru`) alone, 30 training steps, for a profiler.
fn profile(cell: &str) {
    if cell == "mlp" {
        // The reference MLP's training alone, 20 epochs.
        let d = data(32_768);
        let (reference, train) = reference_mlp();
        let t = Instant::now();
        for _ in 0..20 {
            ForwardModel::train(&d, &reference, &train, &default_device(), &|_, _| {}).unwrap();
        }
        println!("reference MLP: {:.0} samples/s over 20 epochs", 20.0 * 32_768.0 / t.elapsed().as_secs_f64());
        return;
    }
    let ad = default_device().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let hidden = 200;
    let (x, target) = sequences(&mut rng, hidden, &ad);
    let config = RecurrentConfig::new(INPUT, hidden, 2);
    let cpu = cpu_seconds;
    let steps = 30;
    // A warm-up step, then `steps` steps timed (wall and CPU time).
    let (ms, cpu_ms) = if cell == "lstm" {
        let mut t = StepTimer::new(config.init_lstm(&mut rng, &ad).expect("a valid config"));
        t.run(1, &x, &target, |m: &Lstm, x| m.forward(x, None).0);
        let c0 = cpu();
        t.best_ms = f64::INFINITY;
        t.run(steps, &x, &target, |m: &Lstm, x| m.forward(x, None).0);
        (t.best_ms, (cpu() - c0) * 1e3 / steps as f64)
    } else {
        let mut t = StepTimer::new(config.init_gru(&mut rng, &ad).expect("a valid config"));
        t.run(1, &x, &target, |m: &Gru, x| m.forward(x, None).0);
        let c0 = cpu();
        t.best_ms = f64::INFINITY;
        t.run(steps, &x, &target, |m: &Gru, x| m.forward(x, None).0);
        (t.best_ms, (cpu() - c0) * 1e3 / steps as f64)
    };
    println!("{cell} 2 x 200: {ms:.1} ms per step (wall), {cpu_ms:.1} ms CPU time per step (all threads)");
    // The step in parts: the forward alone, forward + backward, the whole step (CPU time).
    let (fwd, bwd) = if cell == "lstm" {
        phases(
            config.init_lstm(&mut rng, &ad).expect("a valid config"),
            |m: &Lstm, x| m.forward(x, None).0,
            &x,
            &target,
        )
    } else {
        phases(config.init_gru(&mut rng, &ad).expect("a valid config"), |m: &Gru, x| m.forward(x, None).0, &x, &target)
    };
    println!(
        "  forward (incl. loss) {fwd:.1} ms, backward {:.1} ms, optimiser and the rest {:.1} ms (CPU time per step)",
        bwd - fwd,
        cpu_ms - bwd
    );
}

/// The process's CPU time (user + system, all threads) from /proc, in seconds (0 elsewhere).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    // Fields 14 and 15 (utime, stime, in 1/100 s) are the 12th and 13th after the name.
    let f: Vec<f64> = after.split_whitespace().map(|v| v.parse().unwrap_or(0.0)).collect();
    f.get(11).zip(f.get(12)).map(|(u, s)| (u + s) / 100.0).unwrap_or(0.0)
}

/// CPU ms per step of the forward (with the loss) alone and of forward + backward.
fn phases<M: Module>(
    model: M,
    forward: impl Fn(&M, Tensor<3>) -> Tensor<3>,
    x: &Tensor<3>,
    target: &Tensor<3>,
) -> (f64, f64) {
    let cpu = cpu_seconds;
    let steps = 30;
    let loss = |m: &M| {
        let d = forward(m, x.clone()) - target.clone();
        (d.clone() * d).mean()
    };
    let _ = GradientsParams::from_grads(loss(&model).backward(), &model);
    let c0 = cpu();
    for _ in 0..steps {
        let _ = loss(&model).into_scalar::<f32>();
    }
    let c1 = cpu();
    for _ in 0..steps {
        let _ = GradientsParams::from_grads(loss(&model).backward(), &model);
    }
    let c2 = cpu();
    ((c1 - c0) * 1e3 / steps as f64, (c2 - c1) * 1e3 / steps as f64)
}

// --- Issue 11: one training on one thread and on two ------------------------------------------

/// The process's (context switches of all its threads, user CPU s, system CPU s) from /proc
/// (zeros elsewhere).
fn proc_counters() -> [f64; 3] {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    // Fields 14 and 15 (utime, stime) are the 12th and 13th after the name.
    let f: Vec<f64> = after.split_whitespace().map(|v| v.parse().unwrap_or(0.0)).collect();
    let get = |i: usize| f.get(i).copied().unwrap_or(0.0);
    let mut switches = 0.0;
    for task in std::fs::read_dir("/proc/self/task").into_iter().flatten().flatten() {
        let status = std::fs::read_to_string(task.path().join("status")).unwrap_or_default();
        for line in status.lines().filter(|l| l.contains("ctxt_switches:")) {
            switches += line.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
        }
    }
    [switches, get(11) / 100.0, get(12) / 100.0]
}

/// Where the second thread's time goes in one training: the reference MLP's and the default
/// FM's epoch (wall rate, and per epoch the user and system CPU seconds and minor page faults of
/// the whole process, and the context switches of its threads), each on the global pool from the main thread and inside pools of one and
/// two threads, interleaved round by round (best rate and least CPU of 5 rounds).
fn threads() {
    let device = default_device();
    let d = data(32_768);
    let quiet = |_: usize, _: f64| {};
    let (reference, r_train) = reference_mlp();
    let fm = FmConfig::default();
    let train = TrainConfig { epochs: 1, ..TrainConfig::default() };
    let epoch = |c: &FmConfig, t: &TrainConfig| {
        let (start, c0) = (Instant::now(), proc_counters());
        let r = ForwardModel::train(&d, c, t, &device, &quiet).unwrap().1;
        let wall = start.elapsed().as_secs_f64();
        let c1 = proc_counters();
        [r.samples as f64 / wall, c1[1] - c0[1], c1[2] - c0[2], c1[0] - c0[0]]
    };
    let modes = ["global pool, from main", "pool of 1, inside", "pool of 2, inside"];
    println!("global pool: {} threads; 5 interleaved rounds", cpu_threads());
    let mut best = [[[0.0f64; 4]; 2]; 3];
    for round in 0..5 {
        for (k, b) in best.iter_mut().enumerate() {
            let run = || [epoch(&reference, &r_train), epoch(&fm, &train)];
            let r = match k {
                0 => run(),
                1 => with_threads(1, run),
                _ => with_threads(2, run),
            };
            for (b, r) in b.iter_mut().zip(r) {
                for (j, (b, r)) in b.iter_mut().zip(r).enumerate() {
                    *b = if round == 0 {
                        r
                    } else if j == 0 {
                        b.max(r)
                    } else {
                        b.min(r)
                    };
                }
            }
        }
    }
    for (m, b) in modes.iter().zip(best) {
        for (name, b) in ["reference", "FM default"].iter().zip(b) {
            println!(
                "  {m:<24} {name:<11} {:>9.0} samples/s   user {:.2} s  sys {:.2} s  context switches {:>7.0}",
                b[0], b[1], b[2], b[3]
            );
        }
    }
    // The LSTM 2 x 200 stack's training step the same three ways.
    let ad = default_device().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (x, target) = sequences(&mut rng, 200, &ad);
    let lstm = RecurrentConfig::new(INPUT, 200, 2).init_lstm(&mut rng, &ad).expect("a valid config");
    let mut timer = StepTimer::new(lstm);
    let mut step_ms = [f64::INFINITY; 3];
    for _ in 0..3 {
        for (k, ms) in step_ms.iter_mut().enumerate() {
            let mut run = || {
                timer.best_ms = f64::INFINITY;
                timer.run(4, &x, &target, |m: &Lstm, x| m.forward(x, None).0);
                timer.best_ms
            };
            let t = match k {
                0 => run(),
                1 => with_threads(1, run),
                _ => with_threads(2, run),
            };
            *ms = ms.min(t);
        }
    }
    for (m, ms) in modes.iter().zip(step_ms) {
        println!("  {m:<24} LSTM 2 x 200 {ms:>8.1} ms per step");
    }
}
