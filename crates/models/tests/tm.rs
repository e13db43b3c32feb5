//! The trajectory model on the linear world of `common`: edge padding, learning straight-line
//! trajectories, checkpoints and exports, refusals, determinism, and the FM/IM-aided training.

mod common;

use causarm_dataset::{Matrix, Trajectory};
use causarm_models::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn quiet(_: usize, _: f64) {}

/// A trajectory of the linear world through the given joint configurations (the effector follows
/// them: `ef = A theta + c`).
fn through(episode: u64, thetas: &[[f32; 2]]) -> Trajectory {
    let mut states = Vec::new();
    for th in thetas {
        let ef = [
            common::A[0][0] * th[0] + common::A[0][1] * th[1] + common::C[0],
            common::A[1][0] * th[0] + common::A[1][1] * th[1] + common::C[1],
        ];
        states.extend_from_slice(&[th[0], th[1], ef[0], ef[1]]);
    }
    let t = thetas.len() - 1;
    let actions = thetas.windows(2).flat_map(|w| [w[1][0] - w[0][0], w[1][1] - w[0][1]]).collect();
    Trajectory { episode, states: Matrix::new(t + 1, 4, states).unwrap(), actions: Matrix::new(t, 2, actions).unwrap() }
}

/// `n` straight lines of `steps` steps from a random start to a random goal (joints in
/// [-1, 1]): `s(t) = s(0) + t / T (s(T) - s(0))`.
fn straight_lines(n: usize, steps: usize, seed: u64) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|e| {
            let a = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
            let b = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
            let thetas: Vec<[f32; 2]> = (0..=steps)
                .map(|t| {
                    let f = t as f32 / steps as f32;
                    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
                })
                .collect();
            through(e as u64, &thetas)
        })
        .collect()
}

/// The MAE of a group over the padded steps of the plan that jumps to the goal at once
/// (`s^(t) = s(T)` at every step).
fn jump_error(data: &TrajectorySet, group: &str) -> f64 {
    let (_, cols) = data.layout().require_state(group).unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for i in 0..data.len() {
        let (goal, padded) = (data.goals(), data.padded(i));
        for t in 0..data.steps() {
            for c in cols.clone() {
                sum += (padded.row(t)[c] - goal.row(i)[c]).abs() as f64;
                n += 1;
            }
        }
    }
    sum / n as f64
}

fn set(trajectories: &[Trajectory], steps: usize) -> TrajectorySet {
    TrajectorySet::from_trajectories(&common::layout(), trajectories, steps).unwrap()
}

/// A small, fast TM: 1 x 24 units, heads of 16, `L = 8`.
fn small(cell: RecurrentCell) -> TmConfig {
    TmConfig { cell, layers: 1, units: 24, head: vec![16], steps: 8, ..TmConfig::default() }
}

fn quick_train(epochs: usize, seed: u64) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: 16,
        optimizer: OptimizerConfig::adam(1e-2),
        schedule: LrSchedule::Cosine { final_fraction: 0.05 },
        seed,
        early_stopping: None,
    }
}

#[test]
fn edge_padding_repeats_the_last_state_and_never_cuts() {
    // Rows [1, 2], [3, 4] padded to four: the last row repeated.
    assert_eq!(edge_pad(&[1.0, 2.0, 3.0, 4.0], 2, 4).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 3.0, 4.0, 3.0, 4.0]);
    assert_eq!(edge_pad(&[1.0, 2.0], 2, 1).unwrap(), vec![1.0, 2.0]);
    let err = edge_pad(&[1.0, 2.0, 3.0, 4.0], 2, 1).unwrap_err();
    assert!(err.to_string().contains("shorter than a trajectory of 2 steps"), "{err}");
    assert!(edge_pad(&[], 2, 3).is_err());
    assert!(edge_pad(&[1.0, 2.0, 3.0], 2, 3).is_err());

    // Episodes of 3 and 5 steps padded to L = 5: s(1..T), then s(T) repeated; the true lengths kept.
    let trajs = vec![
        through(7, &[[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.1]]),
        through(9, &[[0.5, 0.5], [0.4, 0.5], [0.3, 0.5], [0.2, 0.5], [0.1, 0.5], [0.0, 0.4]]),
    ];
    let s = set(&trajs, 5);
    assert_eq!((s.len(), s.steps(), s.lengths(), s.episodes()), (2, 5, &[3, 5][..], &[7, 9][..]));
    assert_eq!(s.starts().row(0), trajs[0].states.row(0));
    assert_eq!(s.goals().row(0), trajs[0].states.row(3));
    assert_eq!(s.goals().row(1), trajs[1].states.row(5));
    let p = s.padded(0);
    assert_eq!((p.rows(), p.cols()), (5, 4));
    for t in 0..5 {
        assert_eq!(p.row(t), trajs[0].states.row((t + 1).min(3)), "step {}", t + 1);
        assert_eq!(s.padded(1).row(t), trajs[1].states.row(t + 1));
    }
    // The same episodes from their transitions (shuffled rows): the same set.
    let mut tr = common::to_transitions(&trajs, common::layout());
    let order: Vec<usize> = (0..tr.len()).rev().collect();
    tr = tr.select(&order);
    let from_rows = TrajectorySet::from_transitions(&tr, 5).unwrap();
    assert_eq!(from_rows.select(&[1, 0]).unwrap(), s);

    // An episode longer than L is an error naming it, never cut; so is one of a single state or
    // with a missing step.
    let err = TrajectorySet::from_trajectories(&common::layout(), &trajs, 4).unwrap_err();
    assert!(err.to_string().contains("episode 9 has 5 steps"), "{err}");
    let lone = through(3, &[[0.0, 0.0]]);
    let err = TrajectorySet::from_trajectories(&common::layout(), &[lone], 4).unwrap_err();
    assert!(err.to_string().contains("episode 3 has 1 state"), "{err}");
    let gap: Vec<usize> = (0..tr.len()).filter(|&r| !(tr.episode[r] == 9 && tr.step[r] == 2)).collect();
    let err = TrajectorySet::from_transitions(&tr.select(&gap), 5).unwrap_err();
    assert!(err.to_string().contains("episode 9 has no step 2"), "{err}");
    assert!(s.select(&[2]).is_err());
}

#[test]
fn the_tm_learns_straight_line_trajectories() {
    let device = default_device();
    // Lines of 6 steps padded to 8: the last two steps of every target are the goal again.
    let train = set(&straight_lines(96, 6, 1), 8);
    let test = set(&straight_lines(32, 6, 2), 8);
    for cell in [RecurrentCell::Lstm, RecurrentCell::Gru] {
        let epochs = std::cell::Cell::new(0);
        let fast = TrainConfig { optimizer: OptimizerConfig::adam(2e-2), ..quick_train(150, 3) };
        let (tm, report) = TrajectoryModel::train(&train, &small(cell), &fast, &device, &|e, l| {
            assert!(l.is_finite());
            epochs.set(e + 1);
        })
        .unwrap();
        assert_eq!(epochs.get(), 150);
        assert!(report.final_loss() < 5e-3 * report.epoch_losses[0], "{cell:?} {:?}", report.epoch_losses);
        let m = tm.evaluate(&test).unwrap();
        // The moves span up to ~2 rad and ~0.6 m (a sixth of that per step); on unseen lines the
        // plans are within ~1 % of that range and a tenth of the error of jumping to the goal at
        // once (~0.2 rad). (Measured: ~0.019 rad and ~0.007 m for the LSTM; a longer training goes
        // lower, 0.011 rad at 300 epochs or 256 lines, at several times the test's time.)
        for group in ["joints", "effector_position"] {
            let jump = jump_error(&test, group);
            assert!(m.padded.mae(group) < 0.025 && m.padded.mae(group) < 0.1 * jump, "{cell:?} {group}: {m:?}");
            assert!(m.true_steps.mae(group) < 0.025, "{cell:?} {group}: {m:?}");
        }
        assert!(m.loss() < 5e-3 && m.loss_physical < 1e-3, "{cell:?} {m:?}");
        assert_eq!((m.episodes, m.padded.samples, m.true_steps.samples), (32, 32 * 8, 32 * 6));
        // A plan is L states from s(0) to s(T).
        let plans = tm.predict_set(&test).unwrap();
        assert_eq!((plans.len(), plans[0].rows(), plans[0].cols()), (32, 8, 4));
    }
}

#[test]
fn checkpoints_round_trip_bit_exactly_and_refuse_another_layout_or_length() {
    let tmp = common::tmp_dir("tm-checkpoint");
    let dir = tmp.path();
    let device = default_device();
    let data = set(&straight_lines(16, 5, 4), 8);
    let (tm, _) =
        TrajectoryModel::train(&data, &small(RecurrentCell::Gru), &quick_train(2, 5), &device, &quiet).unwrap();
    let path = dir.join("tm.ckpt");
    tm.save(&path).unwrap();
    let back = TrajectoryModel::load_for(&path, &common::layout(), 8, &device).unwrap();
    assert_eq!(back.config(), tm.config());
    assert_eq!(back.flat_weights(), tm.flat_weights());
    let (s0, goal) = (data.starts(), data.goals());
    assert_eq!(back.predict(&s0, &goal).unwrap(), tm.predict(&s0, &goal).unwrap());
    assert_eq!(back.evaluate(&data).unwrap(), tm.evaluate(&data).unwrap());

    // The header names the model and its recurrent network.
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + n]).unwrap();
    assert_eq!(header["kind"], "trajectory_model");
    assert_eq!(header["network"]["kind"], "recurrent");
    assert_eq!(header["network"]["cell"], "gru");
    assert_eq!(header["network"]["steps"], 8);

    // Damaged in place (two bytes flipped in its weights): refused, naming the file and how to
    // redo its job.
    let damaged = dir.join("damaged.ckpt");
    std::fs::copy(&path, &damaged).unwrap();
    let file = common::flip_two_bytes_in_the_middle(&damaged);
    let err = TrajectoryModel::load_for(&damaged, &common::layout(), 8, &device).unwrap_err();
    assert!(matches!(err, ModelError::BadCheckpoint { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains(&file) && text.contains("digest") && text.contains("delete the file and rerun"), "{text}");

    // Another layout, another length, another kind of model: each a clear error.
    let err = TrajectoryModel::load_for(&path, &common::other_layout(), 8, &device).unwrap_err();
    assert!(matches!(err, ModelError::LayoutMismatch { .. }), "{err}");
    let err = TrajectoryModel::load_for(&path, &common::layout(), 40, &device).unwrap_err();
    assert!(err.to_string().contains("trajectory length L") && err.to_string().contains("40"), "{err}");
    let err = ForwardModel::load(&path, &device).unwrap_err();
    assert!(matches!(err, ModelError::WrongKind { .. }), "{err}");
    let fm_path = dir.join("fm.ckpt");
    let fm_cfg = FmConfig { trunk: vec![4], head: vec![], ..FmConfig::default() };
    let tr = common::transitions(2, 10, 1);
    let (fm, _) = ForwardModel::train(&tr, &fm_cfg, &quick_train(1, 0), &device, &quiet).unwrap();
    fm.save(&fm_path).unwrap();
    let err = TrajectoryModel::load(&fm_path, &device).unwrap_err();
    assert!(matches!(err, ModelError::WrongKind { .. }), "{err}");

    // Data of another layout or length are refused too.
    let mut other = common::trajectories(2, 5, 1);
    other.truncate(1);
    let other = TrajectorySet::from_trajectories(&common::other_layout(), &other, 8).unwrap();
    assert!(matches!(tm.evaluate(&other).unwrap_err(), ModelError::LayoutMismatch { .. }));
    let longer = set(&straight_lines(2, 5, 4), 9);
    let err = tm.evaluate(&longer).unwrap_err();
    assert!(err.to_string().contains("trajectory length L"), "{err}");
    let err = TrajectoryModel::train(&longer, &small(RecurrentCell::Lstm), &quick_train(1, 0), &device, &quiet);
    assert!(err.is_err());
    assert!(tm.predict(&s0, &Matrix::new(1, 4, vec![0.0; 4]).unwrap()).is_err());

    // PyTorch's names in the export.
    let st = dir.join("tm.safetensors");
    tm.export_safetensors(&st).unwrap();
    let bytes = std::fs::read(&st).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let h: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let names: Vec<&String> = h.as_object().unwrap().keys().filter(|k| *k != "__metadata__").collect();
    assert_eq!(
        names,
        [
            "heads.0.layers.0.bias",
            "heads.0.layers.0.weight",
            "heads.0.layers.1.bias",
            "heads.0.layers.1.weight",
            "heads.1.layers.0.bias",
            "heads.1.layers.0.weight",
            "heads.1.layers.1.bias",
            "heads.1.layers.1.weight",
            "rnn.bias_hh_l0",
            "rnn.bias_ih_l0",
            "rnn.weight_hh_l0",
            "rnn.weight_ih_l0",
            "trunk.0.bias",
            "trunk.0.weight"
        ]
    );
    // PyTorch layouts: [3 H, 2 state_dim] for the GRU's input weight, [out, in] for a Linear.
    assert_eq!(h["rnn.weight_ih_l0"]["shape"], serde_json::json!([72, 8]));
    assert_eq!(h["heads.1.layers.0.weight"]["shape"], serde_json::json!([16, 24]));
    assert!(h["__metadata__"]["causarm.header"].as_str().unwrap().contains("trajectory_model"));
}

#[test]
fn the_same_seed_gives_the_same_weights_whatever_the_thread_count() {
    let data = set(&straight_lines(40, 5, 6), 8);
    // Batches of 40 rows: the fused recurrence splits them over the threads.
    let train = TrainConfig { batch_size: 40, ..quick_train(2, 0) };
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let t = TrainConfig { seed, ..train.clone() };
            let tm = TrajectoryModel::train(&data, &small(RecurrentCell::Lstm), &t, &default_device(), &quiet);
            tm.unwrap().0.flat_weights()
        })
    };
    let one = run(1, 1);
    assert_eq!(one, run(1, 1), "same seed, same thread count");
    assert_eq!(one, run(2, 1), "same seed, two threads");
    assert_ne!(one, run(1, 2), "another seed");
}

/// A linear forward model and a linear monolithic inverse model of the linear world: exact to
/// f32 rounding (see `tests/models.rs`), trained once for every test that reads them.
fn exact_fm_im() -> (ForwardModel, InverseModel) {
    static MODELS: std::sync::OnceLock<(ForwardModel, InverseModel)> = std::sync::OnceLock::new();
    MODELS.get_or_init(train_exact_fm_im).clone()
}

fn train_exact_fm_im() -> (ForwardModel, InverseModel) {
    let device = default_device();
    let data = common::transitions(20, 100, 1);
    let train = TrainConfig { epochs: 60, batch_size: 64, ..TrainConfig::default() };
    let fm_cfg = FmConfig { trunk: vec![8], head: vec![], activation: Activation::Identity, ..FmConfig::default() };
    let (fm, _) = ForwardModel::train(&data, &fm_cfg, &train, &device, &quiet).unwrap();
    let im_cfg = ImConfig { hidden: vec![8], activation: Activation::Identity, ..ImConfig::default() };
    let (im, _) = InverseModel::train(ImKind::Monolithic, &data, &im_cfg, &train, &device, &quiet).unwrap();
    let test = common::transitions(5, 50, 2);
    assert!(fm.evaluate(&test).unwrap().mae("effector_position") < 1e-5);
    assert!(im.evaluate(&test).unwrap().mae("joints") < 1e-4);
    (fm, im)
}

#[test]
fn aided_training_starts_as_plain_training_and_lowers_its_loss() {
    let device = default_device();
    let (fm, im) = exact_fm_im();
    let data = set(&straight_lines(48, 6, 7), 8);
    let config = small(RecurrentCell::Lstm);

    // Epoch 1 of Alg. 4.2 is L_TM^(I): one epoch gives the very weights of plain training.
    let one = quick_train(1, 8);
    let (plain, r1) = TrajectoryModel::train(&data, &config, &one, &device, &quiet).unwrap();
    let (aided, r2) = TrajectoryModel::train_aided(&data, &config, &one, &fm, &im, &device, &quiet).unwrap();
    assert_eq!(plain.flat_weights(), aided.flat_weights());
    assert_eq!(r1.epoch_losses, r2.epoch_losses);

    // Later epochs descend L_TM^(II) through the frozen FM and IM.
    let (aided, report) =
        TrajectoryModel::train_aided(&data, &config, &quick_train(30, 8), &fm, &im, &device, &quiet).unwrap();
    let l2 = &report.epoch_losses[1..];
    assert!(l2.iter().all(|l| l.is_finite()));
    assert!(report.final_loss() < 0.5 * l2[0], "{l2:?}");
    // The reported loss is the one `aided_loss` measures (up to the last epoch's updates).
    let measured = aided.aided_loss(&data, &fm, &im).unwrap();
    assert!(measured < 2.0 * report.final_loss() + 1e-6, "{measured} vs {:?}", report.final_loss());

    // A plain TM trained to a small error on straight lines has a small L_TM^(II) too (its plans
    // are nearly reachable and reach the goal), a tenth of a barely trained one's.
    let (tm, _) = TrajectoryModel::train(&data, &config, &quick_train(150, 9), &device, &quiet).unwrap();
    let l1 = tm.evaluate(&data).unwrap().loss();
    let l2 = tm.aided_loss(&data, &fm, &im).unwrap();
    let l2_start = plain.aided_loss(&data, &fm, &im).unwrap();
    assert!(l1 < 5e-3 && l2 < 5e-3 && l2 < 0.1 * l2_start, "L_I {l1}, L_II {l2}, after one epoch {l2_start}");

    // Only the monolithic IM reads s'(t); an FM of another layout is refused.
    let tr = common::transitions(4, 20, 3);
    let im_cfg = ImConfig { hidden: vec![4], ..ImConfig::default() };
    let (base, _) = InverseModel::train(ImKind::Base, &tr, &im_cfg, &one, &device, &quiet).unwrap();
    let err = TrajectoryModel::train_aided(&data, &config, &one, &fm, &base, &device, &quiet).unwrap_err();
    assert!(err.to_string().contains("monolithic"), "{err}");
    let mut other = tr.clone();
    other.layout = common::other_layout();
    let fm_cfg = FmConfig { trunk: vec![4], head: vec![], ..FmConfig::default() };
    let (other_fm, _) = ForwardModel::train(&other, &fm_cfg, &one, &device, &quiet).unwrap();
    let err = TrajectoryModel::train_aided(&data, &config, &one, &other_fm, &im, &device, &quiet).unwrap_err();
    assert!(matches!(err, ModelError::LayoutMismatch { .. }), "{err}");
}

#[test]
fn aided_options_beyond_the_thesis() {
    let device = default_device();
    let (fm, im) = exact_fm_im();
    let data = set(&straight_lines(16, 6, 17), 8);
    let anchored = TmConfig { aided: AidedConfig::anchored(), ..small(RecurrentCell::Gru) };
    assert!(TmConfig::default().aided.is_as_written() && !anchored.aided.is_as_written());
    assert_eq!(anchored.aided.name(), "anchored every 1 + 1 x L_TM^(I)");

    // The first epoch is L_TM^(I) whatever the option; later ones descend its own loss.
    let (plain, _) = TrajectoryModel::train(&data, &anchored, &quick_train(1, 4), &device, &quiet).unwrap();
    let (first, _) =
        TrajectoryModel::train_aided(&data, &anchored, &quick_train(1, 4), &fm, &im, &device, &quiet).unwrap();
    assert_eq!(plain.flat_weights(), first.flat_weights());
    let (tm, report) =
        TrajectoryModel::train_aided(&data, &anchored, &quick_train(6, 4), &fm, &im, &device, &quiet).unwrap();
    let own = tm.aided_loss_with(&data, &fm, &im, &anchored.aided).unwrap();
    assert!(own < 2.0 * report.final_loss() + 1e-6 && report.final_loss() < report.epoch_losses[1], "{own} {report:?}");
    // Its loss is L_TM^(II) of the anchored chain plus L_TM^(I), and not the as-written one.
    let only_chain = AidedConfig { elementwise_weight: 0.0, ..AidedConfig::anchored() };
    let l1 = tm.evaluate(&data).unwrap().loss();
    let l2 = tm.aided_loss_with(&data, &fm, &im, &only_chain).unwrap();
    assert!((own - (l2 + l1)).abs() < 1e-4 * own + 1e-7, "{own} vs {l2} + {l1}");

    // The terms step by step average to the loss; on this exact world the truth scores ~0.
    let plans = tm.predict_set(&data).unwrap();
    let mean = |m: &Matrix| m.as_slice().iter().map(|&v| v as f64).sum::<f64>() / m.as_slice().len() as f64;
    for (anchor, loss) in [(None, tm.aided_loss(&data, &fm, &im).unwrap()), (Some(1), l2)] {
        let terms = tm.aided_terms(&data, &plans, &fm, &im, anchor).unwrap();
        assert_eq!((terms.rows(), terms.cols()), (8, 2));
        assert!((mean(&terms) - loss).abs() < 1e-4 * loss + 1e-7, "{anchor:?}: {} vs {loss}", mean(&terms));
    }
    let truth: Vec<Matrix> = (0..data.len()).map(|i| data.padded(i)).collect();
    assert!(mean(&tm.aided_terms(&data, &truth, &fm, &im, Some(1)).unwrap()) < 1e-6);

    // Bad options and plans are clear errors.
    let bad = TmConfig { aided: AidedConfig { anchor_every: Some(0), ..AidedConfig::anchored() }, ..anchored.clone() };
    let err = TrajectoryModel::train_aided(&data, &bad, &quick_train(1, 4), &fm, &im, &device, &quiet).unwrap_err();
    assert!(err.to_string().contains("tm.aided.anchor_every"), "{err}");
    let negative = AidedConfig { elementwise_weight: -1.0, ..AidedConfig::anchored() };
    assert!(tm.aided_loss_with(&data, &fm, &im, &negative).unwrap_err().to_string().contains("elementwise_weight"));
    let err = tm.aided_terms(&data, &truth[1..], &fm, &im, None).unwrap_err();
    assert!(matches!(err, ModelError::Shape { .. }), "{err}");
}
