//! A regression pin: fingerprints (FNV-1a hashes of the bits) of small fixed trainings of every
//! model (weights, epoch losses, test metrics, predictions, checkpoint weights, safetensors
//! tensors, the dense-chain export, mental simulation, a cross-validation summary), recorded from
//! the code before the training core was factored out (issue 10), which had to keep every bit:
//! experiment 1's figures depend on it.
//!
//! A failure means some floating-point operation, its order, or a random draw changed. That may be
//! intended (a new initialisation, another loss): then say so in the commit and re-pin from the
//! printed values. The hashes also depend on Burn's flex backend and its `gemm` kernels, which
//! pick SIMD code by CPU at run time; they were recorded on x86-64 with AVX-512, and a CPU whose
//! kernels sum in another order would need its own pin (the other tests, which compare runs with
//! each other rather than with a pin, would still pass there).

mod common;

use causarm_models::*;

fn fnv(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn f32s(v: &[f32]) -> u64 {
    fnv(v.iter().flat_map(|x| x.to_bits().to_le_bytes()))
}

fn f64s(v: &[f64]) -> u64 {
    fnv(v.iter().flat_map(|x| x.to_bits().to_le_bytes()))
}

fn metrics(m: &Metrics) -> u64 {
    let mut v = vec![m.loss, m.samples as f64];
    for g in &m.groups {
        v.extend([g.mae, g.rmse]);
    }
    f64s(&v)
}

/// The weights part of a checkpoint (after magic, length and JSON header).
fn ckpt_weights(path: &std::path::Path) -> u64 {
    let b = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(b[8..16].try_into().unwrap()) as usize;
    fnv(b[16 + n..].iter().copied())
}

/// The tensor part of a safetensors file, and its tensor entries without the metadata.
fn st_tensors(path: &std::path::Path) -> u64 {
    let b = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let mut h: serde_json::Value = serde_json::from_slice(&b[8..8 + n]).unwrap();
    h.as_object_mut().unwrap().remove("__metadata__");
    fnv(serde_json::to_vec(&h).unwrap().into_iter().chain(b[8 + n..].iter().copied()))
}

/// Recorded at commit 738de87 (before the training core) on x86-64, and re-recorded when the
/// tanh layers moved to `activation::fast_tanh` (issue 11): the tanh models' lines changed then,
/// the sigmoid FM's and the ReLU IM's did not.
const PINNED: &str = "\
fm_default: weights ff4ed8dac105215c losses d4de01496e842b89 metrics 80a886716e38f187 pred 37fbe1f56f231d22 ckpt 05359bae1dcba62e st db59f042798a0eca chain 2299d31feaa88e3f sim ee8ff964e513d4eb
fm_thesis: weights 99a5af625a9be027 losses 010faabb122bd36d metrics 3777e81a6a633702 pred d1312e9708a03260 ckpt dac016a808e72af0 st 075a664f8cf6eca7 chain 84a0e903dc372205 sim 0950ccdacd44e919
fm_sigmoid_l2: weights f54ce2528c65f064 losses b42ac714f5e69d05 metrics 117f2de998040c8f pred 81159bd3ed89e642 ckpt 97d131d2c1617635 st 134e4eea27c5b39b chain a92a513d5755f395 sim 83d0306a1a9eb497
Monolithic: weights 915a135aadba80ac losses 66cf8ff924bb7475 metrics b2f5cfed3fab18b5 pred c5622ca2bd6a55a4 ckpt bc8ef068881466ad st 7ed2f9283cb9e544 chain c69ec810a4405039
PreNetwork: weights dde516da179f66df losses c56f9ef1416fcbdd metrics b733e019c3a897e9 pred f8090b754d1f5c26 ckpt 95e435993c33850e st 27612201fbe57c17 chain ce1f1bbbd6ed29ac
Base: weights 0b5dd9beb6c2901c losses 151941cf6d873b2b metrics 68c580db29ea63e1 pred e2eea0190f007c67 ckpt 3e287e4e8a198e5a st cf356a1dacecfa25 chain 1913e5faaf8d3460
assembly: 9779e814e09f8c8d zero f9ae816c7b15cf12 sampled 71eb92bf76021a76
cv: 3b718472c29e5aaa fold_seed 6d1db36ccba982d2";

#[test]
fn fixed_trainings_keep_every_bit() {
    let data = common::transitions(6, 40, 21);
    let test = common::transitions(3, 40, 22);
    let dir = common::tmp_dir("fingerprint");
    let device = default_device();
    let quiet = |_: usize, _: f64| {};
    let mut out = Vec::new();
    let fms = [
        (
            "fm_default",
            FmConfig { trunk: vec![16, 12], head: vec![8], ..FmConfig::default() },
            TrainConfig { epochs: 3, batch_size: 50, ..TrainConfig::default() },
        ),
        (
            "fm_thesis",
            FmConfig { trunk: vec![10], head: vec![6], ..FmConfig::thesis() },
            TrainConfig { epochs: 3, batch_size: 64, seed: 5, ..TrainConfig::thesis_fm() },
        ),
        (
            "fm_sigmoid_l2",
            FmConfig { trunk: vec![9], head: vec![], activation: Activation::Sigmoid, ..FmConfig::default() },
            TrainConfig {
                epochs: 2,
                batch_size: 1000,
                optimizer: OptimizerConfig { weight_decay: 1e-3, ..OptimizerConfig::adam(1e-2) },
                seed: 9,
                ..TrainConfig::default()
            },
        ),
    ];
    for (name, config, train) in &fms {
        let (fm, report) = ForwardModel::train(&data, config, train, &device, &quiet).unwrap();
        let p = dir.join(format!("{name}.ckpt"));
        fm.save(&p).unwrap();
        let s = dir.join(format!("{name}.safetensors"));
        fm.export_safetensors(&s).unwrap();
        let pred = fm.predict(&test.states, &test.actions).unwrap();
        let chain = serde_json::to_vec(&fm.export_dense_chain()).unwrap();
        let sim = mental_simulation(&fm, &common::trajectories(3, 40, 22), 5, 5).unwrap();
        let sim: Vec<f64> = sim.heads.iter().flat_map(|h| h.mean.iter().chain(&h.std).copied()).collect();
        out.push(format!(
            "{name}: weights {:016x} losses {:016x} metrics {:016x} pred {:016x} ckpt {:016x} st {:016x} chain {:016x} sim {:016x}",
            f32s(&fm.flat_weights()),
            f64s(&report.epoch_losses),
            metrics(&fm.evaluate(&test).unwrap()),
            f32s(pred.as_slice()),
            ckpt_weights(&p),
            st_tensors(&s),
            fnv(chain),
            f64s(&sim),
        ));
    }
    let im_cfg = ImConfig { hidden: vec![12, 8], ..ImConfig::default() };
    let ims = [
        (
            ImKind::Monolithic,
            im_cfg.clone().relu(),
            TrainConfig { epochs: 3, batch_size: 40, ..TrainConfig::thesis_im_monolithic() },
        ),
        (
            ImKind::PreNetwork,
            im_cfg.clone(),
            TrainConfig { epochs: 3, batch_size: 70, seed: 3, ..TrainConfig::default() },
        ),
        (
            ImKind::Base,
            ImConfig { linear_skip: false, ..im_cfg.clone() },
            TrainConfig { epochs: 2, batch_size: 33, seed: 4, ..TrainConfig::default() },
        ),
    ];
    let mut trained = Vec::new();
    for (kind, config, train) in &ims {
        let (im, report) = InverseModel::train(*kind, &data, config, train, &device, &quiet).unwrap();
        let p = dir.join(format!("{kind:?}.ckpt"));
        im.save(&p).unwrap();
        let s = dir.join(format!("{kind:?}.safetensors"));
        im.export_safetensors(&s).unwrap();
        let pred = im.predict(&test.states, &test.next_states).unwrap();
        out.push(format!(
            "{kind:?}: weights {:016x} losses {:016x} metrics {:016x} pred {:016x} ckpt {:016x} st {:016x} chain {:016x}",
            f32s(&im.flat_weights()),
            f64s(&report.epoch_losses),
            metrics(&im.evaluate(&test).unwrap()),
            f32s(pred.as_slice()),
            ckpt_weights(&p),
            st_tensors(&s),
            fnv(serde_json::to_vec(&im.export_dense_chain()).unwrap()),
        ));
        trained.push(im);
    }
    let assembly = ImAssembly::new(trained[1].clone(), trained[2].clone()).unwrap();
    out.push(format!(
        "assembly: {:016x} zero {:016x} sampled {:016x}",
        metrics(&assembly.evaluate(&test).unwrap()),
        metrics(&trained[2].evaluate_with(&test, ThetaSource::Zero).unwrap()),
        metrics(&trained[2].evaluate_with(&test, ThetaSource::Sampled { pool: &data, seed: 1 }).unwrap()),
    ));
    let folds = FoldSplit::Episodes { k: 3, seed: 1 }.folds(&data).unwrap();
    let (config, train) = (&fms[0].1, &fms[0].2);
    let runs = cross_validate(&data, &folds, |fold, tr, te| {
        let cfg = TrainConfig { seed: fold_seed(train.seed, fold.index), ..train.clone() };
        let (fm, report) = ForwardModel::train(tr, config, &cfg, &device, &quiet)?;
        Ok((fm.evaluate(te)?, report))
    })
    .unwrap();
    let (metrics, reports) = runs.into_iter().unzip();
    let cv = CvReport::new(metrics, reports);
    let cv: Vec<f64> = cv.summary.iter().flat_map(|g| [g.mean_mae, g.std_mae]).collect();
    out.push(format!("cv: {:016x} fold_seed {:016x}", f64s(&cv), fold_seed(7, 3)));
    std::fs::remove_dir_all(&dir).unwrap();
    let text = out.join("\n");
    if kernels_of_the_pin() {
        assert!(text == PINNED, "the fingerprints changed; now:\n{text}\npinned:\n{PINNED}");
    }
}

/// Whether this CPU runs the matrix kernels the pin was recorded with (x86-64 with AVX-512): on
/// another, the sums may run in another order and the pin does not apply.
fn kernels_of_the_pin() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
