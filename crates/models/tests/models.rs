//! The models on a known linear world: they learn it, invert it, survive a checkpoint, refuse
//! another layout, and train deterministically.

mod common;

use causarm_models::*;

fn quick_fm() -> (FmConfig, TrainConfig) {
    let config = FmConfig { trunk: vec![32], head: vec![], ..FmConfig::default() };
    let train =
        TrainConfig { epochs: 60, batch_size: 32, optimizer: OptimizerConfig::adam(1e-2), ..TrainConfig::default() };
    (config, train)
}

fn quiet(_: usize, _: f64) {}

/// Cross-validation of a model trained by `fit`: fold `i` trains with seed
/// [`fold_seed`]`(train.seed, i)` and is scored on its test episodes; `progress(fold, epoch, loss)`.
fn cv_report<M>(
    data: &causarm_dataset::Transitions,
    folds: &[causarm_dataset::Fold],
    train: &TrainConfig,
    fit: impl Fn(&causarm_dataset::Transitions, &TrainConfig, &dyn Fn(usize, f64)) -> Result<(M, TrainReport)> + Sync,
    evaluate: impl Fn(&M, &causarm_dataset::Transitions) -> Result<Metrics> + Sync,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> CvReport {
    let runs = cross_validate(data, folds, |fold, tr, te| {
        let cfg = TrainConfig { seed: fold_seed(train.seed, fold.index), ..train.clone() };
        let (model, report) = fit(tr, &cfg, &|e, l| progress(fold.index, e, l))?;
        Ok((evaluate(&model, te)?, report))
    })
    .unwrap();
    let (metrics, reports) = runs.into_iter().unzip();
    CvReport::new(metrics, reports)
}

fn cv_fm(
    data: &causarm_dataset::Transitions,
    folds: &[causarm_dataset::Fold],
    config: &FmConfig,
    train: &TrainConfig,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> CvReport {
    let fit = |tr: &_, cfg: &_, p: &dyn Fn(usize, f64)| ForwardModel::train(tr, config, cfg, &default_device(), p);
    cv_report(data, folds, train, fit, ForwardModel::evaluate, progress)
}

#[test]
fn fm_learns_the_linear_world_to_near_zero_error() {
    let data = common::transitions(20, 100, 1);
    let test = common::transitions(5, 100, 2);
    let device = default_device();

    // A linear network recovers the linear world exactly (normalisation, residual and loss are
    // exact): errors at f32 rounding level.
    let linear = FmConfig { trunk: vec![8], head: vec![], activation: Activation::Identity, ..FmConfig::default() };
    let (config, train) = quick_fm();
    let (fm, _) = ForwardModel::train(&data, &linear, &train, &device, &quiet).unwrap();
    let m = fm.evaluate(&test).unwrap();
    assert!(m.mae("joints") < 1e-5 && m.mae("effector_position") < 1e-5, "{m:?}");

    // The default tanh architecture: to within 1 % of the step sizes (~0.06 rad, ~0.02 m).
    let epochs = std::cell::Cell::new(0);
    let (fm, report) = ForwardModel::train(&data, &config, &train, &device, &|e, l| {
        assert!(l.is_finite());
        epochs.set(e + 1);
    })
    .unwrap();
    assert_eq!(epochs.get(), train.epochs);
    assert_eq!(report.epoch_losses.len(), train.epochs);
    assert!(report.final_loss() < 1e-3 * report.epoch_losses[0], "{:?}", report.epoch_losses);
    let m = fm.evaluate(&test).unwrap();
    assert!(m.mae("joints") < 6e-4, "{m:?}");
    assert!(m.mae("effector_position") < 2e-4, "{m:?}");
    assert_eq!(m.groups[0].unit, "rad");
    assert_eq!(m.groups[1].unit, "m");

    // Mental simulation: E(1) is the one-step error on those windows; errors stay small.
    let trajs = common::trajectories(5, 100, 2);
    let sim = mental_simulation(&fm, &trajs, 10, 10).unwrap();
    assert_eq!(sim.windows, 5 * 10);
    let ef = sim.head("effector_position").unwrap();
    assert_eq!(ef.mean.len(), 10);
    assert!(ef.mean.iter().chain(&ef.std).all(|v| v.is_finite()));
    assert!(ef.mean[9] < 20.0 * m.mae("effector_position").max(1e-5), "{ef:?}");
}

#[test]
fn thesis_style_fm_predicting_the_next_state_also_learns() {
    let data = common::transitions(20, 100, 3);
    let config = FmConfig { trunk: vec![32], head: vec![16], predict_delta: false, ..FmConfig::default() };
    let train = TrainConfig { epochs: 30, batch_size: 64, ..TrainConfig::default() };
    let (fm, _) = ForwardModel::train(&data, &config, &train, &default_device(), &quiet).unwrap();
    let m = fm.evaluate(&common::transitions(5, 100, 4)).unwrap();
    assert!(m.mae("effector_position") < 5e-3, "{m:?}");
}

#[test]
fn inverse_models_invert_the_linear_world() {
    let data = common::transitions(20, 100, 5);
    let test = common::transitions(5, 100, 6);
    let device = default_device();
    let config = ImConfig { hidden: vec![32], ..ImConfig::default() };
    let train = TrainConfig { epochs: 40, batch_size: 64, ..TrainConfig::default() };

    // Monolithic: a(t) from s(t) and the effector alone at t+1 (A is invertible).
    let (mono, _) = InverseModel::train(ImKind::Monolithic, &data, &config, &train, &device, &quiet).unwrap();
    assert_eq!(mono.input_columns().len(), 4 + 2);
    let m = mono.evaluate(&test).unwrap();
    assert!(m.mae("joints") < 2e-3, "monolithic {m:?}");
    let relu = ImConfig { hidden: vec![32], ..ImConfig::default() }.relu();
    let (mono_relu, _) = InverseModel::train(ImKind::Monolithic, &data, &relu, &train, &device, &quiet).unwrap();
    assert!(mono_relu.evaluate(&test).unwrap().mae("joints") < 3e-3);

    // The assembly: pre-network theta(t+1), then the base IM on the full next state.
    let (pre, _) = InverseModel::train(ImKind::PreNetwork, &data, &config, &train, &device, &quiet).unwrap();
    let (base, _) = InverseModel::train(ImKind::Base, &data, &config, &train, &device, &quiet).unwrap();
    assert!(pre.evaluate(&test).unwrap().mae("joints") < 2e-3);
    let truth = base.evaluate_with(&test, ThetaSource::True).unwrap().mae("joints");
    let assembly = ImAssembly::new(pre.clone(), base.clone()).unwrap();
    let assembled = assembly.evaluate(&test).unwrap().mae("joints");
    let zero = base.evaluate_with(&test, ThetaSource::Zero).unwrap().mae("joints");
    let sampled = base.evaluate_with(&test, ThetaSource::Sampled { pool: &data, seed: 7 }).unwrap().mae("joints");
    assert!(truth < 2e-3 && assembled < 5e-3, "truth {truth}, assembly {assembled}");
    // The baselines lose theta(t+1), which the base IM leans on.
    assert!(
        zero > 10.0 * assembled && sampled > 10.0 * assembled,
        "zero {zero}, sampled {sampled}, assembly {assembled}"
    );
    // The assembly ignores the joints of the next state it is given.
    let mut blind = test.next_states.clone().into_vec();
    for r in 0..test.len() {
        blind[r * 4] = 99.0;
        blind[r * 4 + 1] = -99.0;
    }
    let blind = causarm_dataset::Matrix::new(test.len(), 4, blind).unwrap();
    assert_eq!(
        assembly.predict(&test.states, &blind).unwrap(),
        assembly.predict(&test.states, &test.next_states).unwrap()
    );
    assert!(base.predict_with(&test.states, &test.next_states, ThetaSource::PreNetwork(&base)).is_err());
}

#[test]
fn checkpoints_round_trip_exactly_and_refuse_another_layout() {
    let tmp = common::tmp_dir("ckpt");
    let dir = tmp.path();
    let data = common::transitions(10, 50, 8);
    let device = default_device();
    let (config, train) = quick_fm();
    let train = TrainConfig { epochs: 3, ..train };
    let (fm, _) = ForwardModel::train(&data, &config, &train, &device, &quiet).unwrap();
    let path = dir.join("fm.ckpt");
    fm.save(&path).unwrap();
    assert!(!dir.join("fm.ckpt.tmp").exists());
    let back = ForwardModel::load(&path, &device).unwrap();
    assert_eq!(back.config(), fm.config());
    assert_eq!(back.train_config(), fm.train_config());
    assert_eq!(back.layout(), fm.layout());
    assert_eq!(back.flat_weights(), fm.flat_weights());
    let (p0, p1) =
        (fm.predict(&data.states, &data.actions).unwrap(), back.predict(&data.states, &data.actions).unwrap());
    assert_eq!(p0.as_slice(), p1.as_slice(), "predictions after a round trip differ");
    ForwardModel::load_for(&path, &common::layout(), &device).unwrap();

    // Another layout: refused on load and on evaluation, naming both layouts.
    let err = ForwardModel::load_for(&path, &common::other_layout(), &device).unwrap_err();
    assert!(matches!(err, ModelError::LayoutMismatch { .. }), "{err}");
    assert!(err.to_string().contains("object_position") && err.to_string().contains("effector_position"), "{err}");
    let mut other = data.clone();
    other.layout = common::other_layout();
    assert!(matches!(fm.evaluate(&other), Err(ModelError::LayoutMismatch { .. })));

    // Another kind, a damaged file, a missing file.
    assert!(matches!(InverseModel::load(&path, &device), Err(ModelError::WrongKind { .. })));
    std::fs::write(dir.join("junk.ckpt"), b"not a checkpoint at all").unwrap();
    assert!(matches!(ForwardModel::load(dir.join("junk.ckpt"), &device), Err(ModelError::BadCheckpoint { .. })));
    let mut cut = std::fs::read(&path).unwrap();
    cut.truncate(cut.len() - 10);
    std::fs::write(dir.join("cut.ckpt"), cut).unwrap();
    assert!(matches!(ForwardModel::load(dir.join("cut.ckpt"), &device), Err(ModelError::BadCheckpoint { .. })));
    assert!(matches!(ForwardModel::load(dir.join("none.ckpt"), &device), Err(ModelError::Io { .. })));

    // An inverse model round-trips too.
    let im_cfg = ImConfig { hidden: vec![8], ..ImConfig::default() };
    let (im, _) = InverseModel::train(ImKind::PreNetwork, &data, &im_cfg, &train, &device, &quiet).unwrap();
    im.save(dir.join("im.ckpt")).unwrap();
    let im_back = InverseModel::load_for(dir.join("im.ckpt"), &common::layout(), &device).unwrap();
    assert_eq!(im_back.kind(), ImKind::PreNetwork);
    assert_eq!(
        im.predict(&data.states, &data.next_states).unwrap(),
        im_back.predict(&data.states, &data.next_states).unwrap()
    );

    // SafeTensors with PyTorch's names and [out, in] weights.
    let st = dir.join("fm.safetensors");
    fm.export_safetensors(&st).unwrap();
    let bytes = std::fs::read(&st).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["trunk.0.weight"]["shape"], serde_json::json!([32, 6]));
    assert_eq!(header["trunk.0.bias"]["shape"], serde_json::json!([32]));
    assert_eq!(header["heads.1.layers.0.weight"]["shape"], serde_json::json!([2, 32]));
    assert!(header["__metadata__"]["causarm.header"].as_str().unwrap().contains("effector_position"));
}

#[test]
fn same_seed_same_weights_whatever_the_thread_count() {
    let data = common::transitions(8, 50, 9);
    // Wide enough that the backend's matrix products go parallel.
    let config = FmConfig { trunk: vec![256, 256], head: vec![], ..FmConfig::default() };
    let train = TrainConfig { epochs: 2, batch_size: 200, ..TrainConfig::default() };
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let t = TrainConfig { seed, ..train.clone() };
            ForwardModel::train(&data, &config, &t, &default_device(), &quiet).unwrap().0.flat_weights()
        })
    };
    let one = run(1, 11);
    assert_eq!(one, run(1, 11), "same seed, same thread count");
    assert_eq!(one, run(2, 11), "same seed, two threads");
    assert_ne!(one, run(1, 12), "another seed");
}

#[test]
fn dense_chain_export_predicts_as_the_burn_model() {
    let data = common::transitions(10, 50, 10);
    let device = default_device();
    let train = TrainConfig { epochs: 5, batch_size: 64, ..TrainConfig::default() };
    for (act, delta, linear_skip) in [
        (Activation::Tanh, true, true),
        (Activation::Relu, false, false),
        (Activation::Sigmoid, true, false),
        (Activation::Tanh, false, true),
    ] {
        let config = FmConfig {
            trunk: vec![16, 12],
            head: vec![8, 6],
            activation: act,
            predict_delta: delta,
            linear_skip,
            ..FmConfig::default()
        };
        let (fm, _) = ForwardModel::train(&data, &config, &train, &device, &quiet).unwrap();
        let chain = fm.export_dense_chain();
        chain.validate().unwrap();
        assert_eq!(chain.inputs(), 6);
        assert_eq!(chain.outputs(), 4);
        assert_eq!(chain.layers.len(), 2 + 3);
        assert_eq!(chain.layers.last().unwrap().activation, Activation::Identity);
        // Head layers after the first are block-diagonal: joints' units never read the effector's.
        let l = &chain.layers[3];
        assert_eq!((l.inputs, l.outputs), (16, 12));
        assert!((0..6).all(|o| (8..16).all(|i| l.weights[o * 16 + i] == 0.0)));
        match (&chain.linear, delta, config.linear_skip) {
            (None, false, false) => {}
            (Some(l), true, false) => {
                // Exactly the identity from s(t) to s(t+1).
                let eye: Vec<f32> = (0..4).flat_map(|o| (0..6).map(move |i| if i == o { 1.0 } else { 0.0 })).collect();
                assert_eq!(l.weights, eye);
            }
            (Some(l), _, true) => assert_eq!((l.outputs, l.inputs), (4, 6)),
            other => panic!("unexpected linear part {other:?}"),
        }
        let pred = fm.predict(&data.states, &data.actions).unwrap();
        let mut worst = 0.0f64;
        for r in 0..data.len() {
            let x: Vec<f32> = data.states.row(r).iter().chain(data.actions.row(r)).copied().collect();
            for (y, p) in chain.forward(&x).iter().zip(pred.row(r)) {
                worst = worst.max((y - *p as f64).abs());
            }
        }
        assert!(worst < 1e-5, "{act:?}: chain and Burn differ by {worst}");
        let json = serde_json::to_string(&chain).unwrap();
        assert_eq!(serde_json::from_str::<DenseChainExport>(&json).unwrap(), chain);
    }
}

#[test]
fn cross_validation_by_episode_scores_each_fold_on_unseen_episodes() {
    let data = common::transitions(6, 40, 11);
    let folds = FoldSplit::Episodes { k: 3, seed: 1 }.folds(&data).unwrap();
    assert_eq!(folds.len(), 3);
    let (config, train) = quick_fm();
    let train = TrainConfig { epochs: 4, ..train };
    let calls = std::sync::Mutex::new(Vec::new());
    let cv = cv_fm(&data, &folds, &config, &train, &|f, e, _| calls.lock().unwrap().push((f, e)));
    assert_eq!(cv.folds.len(), 3);
    // Folds run side by side: every (fold, epoch) once, in any interleaving.
    let mut calls = calls.into_inner().unwrap();
    calls.sort();
    assert_eq!(calls, (0..3).flat_map(|f| (0..4).map(move |e| (f, e))).collect::<Vec<_>>());
    let ef = cv.group("effector_position").unwrap();
    assert_eq!(ef.fold_mae.len(), 3);
    assert!(ef.mean_mae.is_finite() && ef.std_mae >= 0.0);
    // Test episodes are never trained on.
    let seen = causarm_models::cross_validate(&data, &folds, |fold, tr, te| {
        assert_eq!(tr.len() + te.len(), data.len());
        assert!(te.episode.iter().all(|e| !tr.episode.contains(e)));
        Ok(fold.index)
    })
    .unwrap();
    assert_eq!(seen, vec![0, 1, 2]);
    let im_cfg = ImConfig { hidden: vec![8], ..ImConfig::default() };
    let fit = |tr: &_, cfg: &_, p: &dyn Fn(usize, f64)| {
        InverseModel::train(ImKind::Monolithic, tr, &im_cfg, cfg, &default_device(), p)
    };
    let im = cv_report(&data, &folds, &train, fit, InverseModel::evaluate, &|_, _, _| {});
    assert_eq!(im.summary.len(), 1);
    assert_ne!(fold_seed(0, 0), fold_seed(0, 1));
    assert_ne!(fold_seed(0, 1), fold_seed(1, 0));
}

#[test]
fn models_are_send_and_sync() {
    fn send<T: Send>() {}
    fn sync<T: Sync>() {}
    send::<ForwardModel>();
    send::<InverseModel>();
    sync::<ForwardModel>();
    sync::<InverseModel>();
    send::<DenseChainExport>();
    send::<ModelError>();
}

#[test]
fn backends_are_chosen_at_run_time() {
    assert_eq!(BackendKind::default(), BackendKind::Flex);
    assert!(BackendKind::available().contains(&BackendKind::Flex));
    let data = common::transitions(4, 50, 12);
    let (config, train) = quick_fm();
    let train = TrainConfig { epochs: 2, ..train };
    for kind in [BackendKind::Flex, BackendKind::NdArray] {
        match kind.device() {
            Ok(device) => {
                let (fm, _) = ForwardModel::train(&data, &config, &train, &device, &quiet).unwrap();
                assert!(fm.evaluate(&data).unwrap().mae("joints").is_finite());
            }
            // Not compiled in: the error names the cargo feature.
            Err(e) => assert!(!cfg!(feature = "ndarray") && e.to_string().contains("`ndarray`"), "{e}"),
        }
    }
}

#[test]
fn cross_validation_gives_the_same_report_on_one_worker_or_two() {
    let data = common::transitions(10, 30, 12);
    let folds = FoldSplit::five_by_episode(3).folds(&data).unwrap();
    let config = FmConfig { trunk: vec![16], head: vec![], ..FmConfig::default() };
    let train = TrainConfig { epochs: 2, batch_size: 32, ..TrainConfig::default() };
    let cv = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| cv_fm(&data, &folds, &config, &train, &|_, _, _| {}))
    };
    let one = cv(1);
    assert_eq!(one.folds.len(), 5);
    let two = cv(2);
    assert_eq!(one.folds, two.folds, "fold metrics do not depend on the worker count");
    // Each fold differs (its own data and seed), so the order of the results is checked too.
    assert_ne!(one.folds[0], one.folds[1]);
}

#[test]
fn jobs_come_back_in_order_and_the_first_error_wins() {
    for workers in [1, 2, 3] {
        let squares = run_jobs(7, workers, |i| Ok::<_, ModelError>(i * i)).unwrap();
        assert_eq!(squares, vec![0, 1, 4, 9, 16, 25, 36], "{workers} workers");
        let err = run_jobs(7, workers, |i| if i == 2 { Err(ModelError::Empty(format!("job {i}"))) } else { Ok(i) })
            .unwrap_err();
        assert!(err.to_string().contains("job 2"), "{err}");
    }
    assert!(run_jobs(0, 2, Ok::<usize, ModelError>).unwrap().is_empty());
    // Jobs side by side run on one thread each; fewer jobs than workers share the spare threads.
    let threads =
        |n: usize, workers: usize| run_jobs(n, workers, |_| Ok::<_, ModelError>(rayon::current_num_threads()));
    assert_eq!(threads(3, 2).unwrap(), vec![1, 1, 1]);
    assert_eq!(threads(1, 2).unwrap(), vec![2]);
    assert_eq!(threads(2, 5).unwrap(), vec![2, 2]);
}

#[test]
fn the_same_training_writes_the_same_checkpoint_bytes() {
    let data = common::transitions(6, 40, 13);
    let (config, train) = quick_fm();
    let tmp = common::tmp_dir("same-bytes");
    let dir = tmp.path();
    let files = |name: &str| {
        let (fm, _) = ForwardModel::train(&data, &config, &train, &default_device(), &quiet).unwrap();
        let (ckpt, st) = (dir.join(format!("{name}.ckpt")), dir.join(format!("{name}.safetensors")));
        fm.save(&ckpt).unwrap();
        fm.export_safetensors(&st).unwrap();
        (std::fs::read(ckpt).unwrap(), std::fs::read(st).unwrap())
    };
    let (a, b) = (files("a"), files("b"));
    assert!(a.0 == b.0, "checkpoints differ");
    assert!(a.1 == b.1, "safetensors exports differ");
}

/// Rewrites the JSON header of the checkpoint at `path` with `edit`.
fn edit_header(path: &std::path::Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + n]).unwrap();
    edit(&mut header);
    let json = serde_json::to_vec(&header).unwrap();
    let mut out = bytes[..8].to_vec();
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[16 + n..]);
    std::fs::write(path, out).unwrap();
}

#[test]
fn checkpoints_name_their_network_kind_and_refuse_another() {
    let tmp = common::tmp_dir("network-kind");
    let dir = tmp.path();
    let data = common::transitions(4, 30, 14);
    let (config, train) = quick_fm();
    let train = TrainConfig { epochs: 1, ..train };
    let (fm, _) = ForwardModel::train(&data, &config, &train, &default_device(), &quiet).unwrap();
    let path = dir.join("fm.ckpt");
    fm.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + n]).unwrap();
    assert_eq!(header["format"], CHECKPOINT_FORMAT);
    assert_eq!(header["network"]["kind"], "dense");
    assert_eq!(header["network"]["trunk"], serde_json::json!([32]));

    // A recurrent network where a dense one belongs: refused, naming both.
    edit_header(&path, |h| h["network"]["kind"] = "recurrent".into());
    let err = ForwardModel::load(&path, &default_device()).unwrap_err();
    assert!(matches!(err, ModelError::WrongNetwork { .. }), "{err}");
    assert!(err.to_string().contains("recurrent") && err.to_string().contains("dense"), "{err}");

    // A checkpoint of format 1 (before the network kind): refused, naming both versions.
    edit_header(&path, |h| h["format"] = 1.into());
    let err = ForwardModel::load(&path, &default_device()).unwrap_err();
    assert!(matches!(err, ModelError::BadCheckpoint { .. }), "{err}");
    let this = format!("format {CHECKPOINT_FORMAT}");
    assert!(err.to_string().contains("format 1") && err.to_string().contains(&this), "{err}");
}

/// Two bytes flipped in the middle of a saved checkpoint (in its weights, which still decode):
/// every load refuses it, naming the file and how to redo its job, instead of using other
/// weights without a word. A checkpoint of the format before the digest is refused the same way.
#[test]
fn a_checkpoint_damaged_in_place_is_refused_naming_the_file() {
    let tmp = common::tmp_dir("damaged");
    let dir = tmp.path();
    let device = default_device();
    let data = common::transitions(4, 30, 16);
    let config = FmConfig { trunk: vec![64, 64], head: vec![], ..FmConfig::default() };
    let train = TrainConfig { epochs: 1, ..quick_fm().1 };
    let (fm, _) = ForwardModel::train(&data, &config, &train, &device, &quiet).unwrap();
    let im_cfg = ImConfig { hidden: vec![64, 64], ..ImConfig::default() };
    let (im, _) = InverseModel::train(ImKind::Monolithic, &data, &im_cfg, &train, &device, &quiet).unwrap();
    let refused = |err: ModelError, file: &str, what: &str| {
        assert!(matches!(err, ModelError::BadCheckpoint { .. }), "{err}");
        let text = err.to_string();
        assert!(text.contains(file), "the error does not name {file}: {text}");
        assert!(text.contains(what) && text.contains("delete the file and rerun the stage"), "{text}");
    };
    let fm_path = dir.join("fm.ckpt");
    fm.save(&fm_path).unwrap();
    ForwardModel::load(&fm_path, &device).unwrap();
    let file = common::flip_two_bytes_in_the_middle(&fm_path);
    refused(ForwardModel::load(&fm_path, &device).unwrap_err(), &file, "do not match the digest");
    refused(ForwardModel::load_for(&fm_path, &common::layout(), &device).unwrap_err(), &file, "digest");
    let im_path = dir.join("im.ckpt");
    im.save(&im_path).unwrap();
    let file = common::flip_two_bytes_in_the_middle(&im_path);
    refused(InverseModel::load(&im_path, &device).unwrap_err(), &file, "do not match the digest");

    // Saved again, it loads; written by the causarm before digests (format 2, no digest), it is
    // refused as that, naming the file.
    fm.save(&fm_path).unwrap();
    assert_eq!(ForwardModel::load(&fm_path, &device).unwrap().flat_weights(), fm.flat_weights());
    edit_header(&fm_path, |h| {
        h["format"] = 2.into();
        h.as_object_mut().unwrap().remove("weights_sha256").expect("a digest in the header");
    });
    refused(ForwardModel::load(&fm_path, &device).unwrap_err(), &fm_path.display().to_string(), "older causarm");
}

#[test]
fn a_missing_group_is_an_error_naming_it() {
    let data = common::transitions(4, 30, 15);
    let (config, train) = quick_fm();
    let train = TrainConfig { epochs: 1, ..train };
    let (fm, _) = ForwardModel::train(&data, &config, &train, &default_device(), &quiet).unwrap();
    let m = fm.evaluate(&data).unwrap();
    assert_eq!(m.try_mae(causarm_layout::groups::JOINTS).unwrap(), m.mae("joints"));
    let err = m.try_mae(causarm_layout::groups::MAGNET).unwrap_err();
    assert!(matches!(err, ModelError::NoSuchGroup { .. }), "{err}");
    assert!(err.to_string().contains("`magnet`") && err.to_string().contains("effector_position"), "{err}");
    assert!(m.group("joint").is_err());
    let panic = std::panic::catch_unwind(|| m.mae("joint")).unwrap_err();
    assert!(panic.downcast_ref::<String>().unwrap().contains("`joint`"));
    let sim = mental_simulation(&fm, &common::trajectories(2, 20, 15), 3, 3).unwrap();
    assert!(sim.head("effector_position").is_ok());
    assert!(sim.head("object_position").unwrap_err().to_string().contains("`object_position`"));

    // An inverse model needs the joints: a layout without them is refused, naming the group.
    let mut no_joints = data.clone();
    no_joints.layout.state[0].name = "angles".into();
    let im_cfg = ImConfig { hidden: vec![4], ..ImConfig::default() };
    let err =
        InverseModel::train(ImKind::Monolithic, &no_joints, &im_cfg, &train, &default_device(), &quiet).unwrap_err();
    assert!(matches!(err, ModelError::Layout(_)), "{err}");
    assert!(err.to_string().contains("`joints`") && err.to_string().contains("angles"), "{err}");
}
