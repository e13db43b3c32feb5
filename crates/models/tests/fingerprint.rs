//! A regression pin: fingerprints (FNV-1a hashes of the bits) of small fixed trainings of every
//! model (weights, epoch losses, test metrics, predictions, checkpoint weights, safetensors
//! tensors, the dense-chain export, mental simulation, a cross-validation summary), recorded from
//! the code before the training core was factored out (issue 10), which had to keep every bit:
//! experiment 1's figures depend on it.
//!
//! A failure means some floating-point operation, its order, or a random draw changed. That may be
//! intended (a new initialisation, another loss): then say so in the commit and re-pin from the
//! printed values. The hashes also depend on the crate's dense kernel and on Burn's flex backend.
//! The kernel's AVX-512 and portable paths round alike, bit for bit (fused multiply-adds in the
//! same order), so the pin, recorded on x86-64 with AVX-512, holds on any x86-64; elsewhere the
//! comparison is skipped, and the test says so (the other tests, which compare runs with each
//! other rather than with a pin, still run there).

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
/// the sigmoid FM's and the ReLU IM's did not. Re-recorded again when the dense layers' products
/// moved to the crate's AVX-512 kernel (`net::matmul`, issue 11): the weights of every model
/// changed in their last bits (sums over the batch blocked differently); some losses and
/// metrics kept every bit.
const PINNED: &str = "\
fm_default: weights 3e699e70ec18f138 losses 28f7ebc0769a3c29 metrics e226fdccf9afe71f pred eb0009aaa07fef6e ckpt 4259f33d7956cb9e st 89fc74d7992ed996 chain 23a19f45d7e4d29c sim 760b005e6556d706
fm_thesis: weights 37c8cbddd4dc846f losses 010faabb122bd36d metrics 2c5daf4945c31db0 pred 115fc068a33aeeaa ckpt 41d1cdb77a60f0b0 st 3cd90e725eadae27 chain c98e15b1a03e2237 sim c5dce1e486ccadc0
fm_sigmoid_l2: weights cb609dd1a749aae7 losses b42ac714f5e69d05 metrics 117f2de998040c8f pred 81159bd3ed89e642 ckpt d9b9cf7513216b86 st ab528f7593350310 chain a92a513d5755f395 sim 83d0306a1a9eb497
Monolithic: weights 7d4ec1ee9cb5aa77 losses 66cf8ff924bb7475 metrics 389875e3486ceaf6 pred f37f5d9243926a7f ckpt 94430f76feabf0ee st 40a117798c1b00bb chain f110cf380644f794
PreNetwork: weights 3ac481a960024c31 losses 0e64e33908b968bd metrics 934a993345644854 pred 13ab54697558bb7d ckpt 2849e8b3b2bff418 st 1a890d27c271b221 chain e8d5cbbe11fa0e80
Base: weights 3234edf757dbd912 losses e6f8609a33b43dcb metrics 97ed49633c69f6de pred 2d7bde7808d9c837 ckpt 6bf759739acb6cd8 st 01b9b5d97bcbcd4b chain 3ee9a93ba5b8906b
assembly: da0a4b7643723950 zero a93ff7d0576e565a sampled 7b3bf73a7e0e24dc
cv: 6dbb1ffe031001c2 fold_seed 6d1db36ccba982d2";

#[test]
fn fixed_trainings_keep_every_bit() {
    let data = common::transitions(6, 40, 21);
    let test = common::transitions(3, 40, 22);
    let tmp = common::tmp_dir("fingerprint");
    let dir = tmp.path();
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
    let text = out.join("\n");
    if cfg!(target_arch = "x86_64") {
        assert!(text == PINNED, "the fingerprints changed; now:\n{text}\npinned:\n{PINNED}");
    } else {
        eprintln!(
            "fixed_trainings_keep_every_bit: SKIPPED the comparison with the pin (recorded on x86-64; \
             this is {}, whose Burn kernels may round otherwise); the fingerprints here:\n{text}",
            std::env::consts::ARCH
        );
    }
}
