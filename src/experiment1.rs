//! Experiment 1 (learning kinematics, Section 5.1): the FM with 5-fold cross-validation, the
//! inverse-model rows of Table 5.2, mental simulation (Fig. 5.1), and the report.
//!
//! Every stage writes its result under `models/` and is skipped when that file exists (the run
//! directory's `config.toml` guarantees it was made with the same config).

use crate::report::{Row, metrics_json, table, write_atomic};
use anyhow::{Context, Result};
use causarm_datagen::{MotorBabbling, RunConfig, generate};
use causarm_dataset::{Dataset, Transitions};
use causarm_explain::{LinePanel, Series, write_line_panels};
use causarm_models::{
    CvReport, FmConfig, FoldSplit, ForwardModel, ImAssembly, ImConfig, ImKind, InverseModel, MentalSimReport, Metrics,
    ThetaSource, TrainConfig, cross_validate, cross_validate_fm, cross_validate_im, default_device, fold_seed,
    mental_simulation,
};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Experiment 1's model settings (part of the run's `config.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp1Models {
    /// Forward model architecture.
    pub fm: FmConfig,
    /// Forward model training.
    pub fm_train: TrainConfig,
    /// Inverse model architecture (tanh; the ReLU variant swaps the activation).
    pub im: ImConfig,
    /// Monolithic IM with Adam (Table 5.2, row 2).
    pub im_adam_train: TrainConfig,
    /// Monolithic IM with AdamW (Table 5.2, row 1).
    pub im_adamw_train: TrainConfig,
    /// Base IM of the pre-computation approach.
    pub base_train: TrainConfig,
    /// Pre-network.
    pub pre_train: TrainConfig,
    /// Cross-validation folds.
    pub folds: usize,
    /// Fresh babbling trajectories for mental simulation (thesis: 30,000).
    pub mental_trajectories: u64,
    /// Steps of mental simulation (thesis: 10).
    pub mental_horizon: usize,
}

impl Exp1Models {
    /// The settings of a preset: `scale` multiplies the epochs of the quick preset's recipe;
    /// `thesis` takes the thesis's own epochs.
    pub fn for_preset(preset: crate::Preset) -> Self {
        use crate::Preset::*;
        let epochs = |smoke: usize, quick: usize, thesis: usize| match preset {
            Smoke => smoke,
            Quick => quick,
            Thesis => thesis,
        };
        let fm_train = TrainConfig { epochs: epochs(2, 40, 150), ..TrainConfig::default() };
        let im_train = TrainConfig { epochs: epochs(2, 30, 100), ..TrainConfig::default() };
        let adamw = TrainConfig::thesis_im_monolithic();
        Exp1Models {
            fm: FmConfig::default(),
            fm_train,
            im: ImConfig::default(),
            im_adam_train: im_train.clone(),
            im_adamw_train: TrainConfig { epochs: epochs(2, 30, 1000), ..adamw },
            base_train: im_train.clone(),
            pre_train: TrainConfig { epochs: epochs(2, 30, 1000), ..im_train },
            folds: 5,
            mental_trajectories: match preset {
                Smoke => 20,
                Quick => 3000,
                Thesis => 30_000,
            },
            mental_horizon: 10,
        }
    }
}

/// The inverse-model rows of Table 5.2 (and the thesis's baselines), each over the folds.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ImResults {
    monolithic_adam: CvReport,
    monolithic_adamw: CvReport,
    monolithic_relu: CvReport,
    pre_network: CvReport,
    /// Per fold: (base IM with true theta, assembly, theta = 0, theta sampled).
    assembly: Vec<[Metrics; 4]>,
    wall_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct FmResults {
    cv: CvReport,
    wall_s: f64,
}

fn load_or<T: Serialize + for<'de> Deserialize<'de>>(path: &Path, make: impl FnOnce() -> Result<T>) -> Result<T> {
    if let Ok(text) = std::fs::read_to_string(path) {
        if let Ok(v) = serde_json::from_str(&text) {
            tracing::info!(path = %path.display(), "stage done before; skipped");
            return Ok(v);
        }
    }
    let v = make()?;
    write_atomic(path, &serde_json::to_string_pretty(&v).expect("serialises"))?;
    Ok(v)
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt())
}

/// Runs the model stages of experiment 1 on the data already in `dir/data`, and writes the report.
pub fn run_models(
    dir: &Path,
    config: &crate::ExperimentConfig,
    models: &Exp1Models,
    progress: &dyn Fn(&str, u64) -> Box<dyn Fn(u64) + Sync>,
) -> Result<()> {
    let device = default_device();
    let models_dir = dir.join("models");
    std::fs::create_dir_all(&models_dir)?;
    let data = Dataset::open(dir.join("data")).context("opening the experiment's data")?.transitions()?;
    let folds = FoldSplit::five_by_episode(config.seed).folds(&data)?;
    let folds = &folds[..models.folds.min(folds.len())];

    // FM, 5-fold.
    let fm_cv = load_or(&models_dir.join("fm_cv.json"), || {
        let t = Instant::now();
        let bar = progress("FM cv", (folds.len() * models.fm_train.epochs) as u64);
        let epochs = models.fm_train.epochs;
        let cv = cross_validate_fm(&data, folds, &models.fm, &models.fm_train, &device, &|f, e, _| {
            bar((f * epochs + e + 1) as u64)
        })?;
        Ok(FmResults { cv, wall_s: t.elapsed().as_secs_f64() })
    })?;

    // The FM trained on all data, for mental simulation.
    let fm_path = models_dir.join("fm.ckpt");
    let fm = match ForwardModel::load_for(&fm_path, &data.layout, &device) {
        Ok(fm) => fm,
        Err(_) => {
            let bar = progress("FM all", models.fm_train.epochs as u64);
            let (fm, _) = ForwardModel::train(&data, &models.fm, &models.fm_train, &device, &|e, _| bar(e as u64 + 1))?;
            fm.save(&fm_path)?;
            fm.export_safetensors(models_dir.join("fm.safetensors"))?;
            fm
        }
    };

    // Inverse models.
    let im = load_or(&models_dir.join("im_cv.json"), || run_ims(&data, folds, models, &device, progress))?;

    // Mental simulation on fresh babbling trajectories of `horizon` steps.
    let mental = load_or(&models_dir.join("mental_simulation.json"), || {
        let routine = MotorBabbling { steps_per_episode: models.mental_horizon, ..MotorBabbling::default() };
        let run = RunConfig {
            episodes: models.mental_trajectories,
            episodes_per_shard: models.mental_trajectories.min(5000),
            seed: config.seed ^ 0x4D45_4E54_414C,
        };
        let bar = progress("mental", run.episodes);
        generate(&routine, &dir.join("data-mental"), &run, &*bar)?;
        let trajectories = Dataset::open(dir.join("data-mental"))?.trajectories()?;
        Ok(mental_simulation(&fm, &trajectories, models.mental_horizon, 1)?)
    })?;

    write_report(dir, config, models, &data, &fm_cv, &im, &mental)
}

fn run_ims(
    data: &Transitions,
    folds: &[causarm_dataset::Fold],
    models: &Exp1Models,
    device: &causarm_models::Device,
    progress: &dyn Fn(&str, u64) -> Box<dyn Fn(u64) + Sync>,
) -> Result<ImResults> {
    let t = Instant::now();
    let cv = |name: &str, kind: ImKind, cfg: &ImConfig, train: &TrainConfig| -> Result<CvReport> {
        let bar = progress(name, (folds.len() * train.epochs) as u64);
        let epochs = train.epochs;
        Ok(cross_validate_im(kind, data, folds, cfg, train, device, &|f, e, _| bar((f * epochs + e + 1) as u64))?)
    };
    let monolithic_adam = cv("IM adam", ImKind::Monolithic, &models.im, &models.im_adam_train)?;
    let monolithic_adamw = cv("IM adamw", ImKind::Monolithic, &models.im, &models.im_adamw_train)?;
    let monolithic_relu = cv("IM relu", ImKind::Monolithic, &models.im.clone().relu(), &models.im_adam_train)?;
    let pre_network = cv("pre-net", ImKind::PreNetwork, &models.im, &models.pre_train)?;
    let bar = progress("assembly", folds.len() as u64);
    let assembly = cross_validate(data, folds, |fold, tr, te| {
        let seed = |t: &TrainConfig| TrainConfig { seed: fold_seed(t.seed, fold.index), ..t.clone() };
        let (base, _) =
            InverseModel::train(ImKind::Base, tr, &models.im, &seed(&models.base_train), device, &|_, _| {})?;
        let (pre, _) =
            InverseModel::train(ImKind::PreNetwork, tr, &models.im, &seed(&models.pre_train), device, &|_, _| {})?;
        let base_true = base.evaluate_with(te, ThetaSource::True)?;
        let zero = base.evaluate_with(te, ThetaSource::Zero)?;
        let sampled = base.evaluate_with(te, ThetaSource::Sampled { pool: tr, seed: fold.index as u64 })?;
        let assembled = ImAssembly::new(pre, base)?.evaluate(te)?;
        bar(fold.index as u64 + 1);
        Ok([base_true, assembled, zero, sampled])
    })?;
    Ok(ImResults {
        monolithic_adam,
        monolithic_adamw,
        monolithic_relu,
        pre_network,
        assembly,
        wall_s: t.elapsed().as_secs_f64(),
    })
}

fn write_report(
    dir: &Path,
    config: &crate::ExperimentConfig,
    models: &Exp1Models,
    data: &Transitions,
    fm: &FmResults,
    im: &ImResults,
    mental: &MentalSimReport,
) -> Result<()> {
    let g = |cv: &CvReport, name: &str| cv.group(name).map(|s| (s.mean_mae, s.std_mae)).unwrap_or((f64::NAN, f64::NAN));
    let (ef, ef_sd) = g(&fm.cv, "effector_position");
    let (th, th_sd) = g(&fm.cv, "joints");
    let col = |i: usize| mean_std(&im.assembly.iter().map(|m| m[i].mae("joints")).collect::<Vec<_>>());
    let rows = vec![
        Row::new(
            "fm.effector_position.mae_m",
            "FM effector position MAE",
            ef,
            Some(ef_sd),
            Some("experiment_1.fm_mae_effector_m"),
            "m",
        ),
        Row::new("fm.joints.mae_rad", "FM joints MAE", th, Some(th_sd), Some("experiment_1.fm_mae_joints_rad"), "rad"),
        {
            let (m, s) = g(&im.monolithic_adam, "joints");
            Row::new(
                "im.monolithic_adam.mae_rad",
                "IM monolithic, Adam",
                m,
                Some(s),
                Some("experiment_1.im_monolithic_adam_mae_rad"),
                "rad",
            )
        },
        {
            let (m, s) = g(&im.monolithic_adamw, "joints");
            Row::new(
                "im.monolithic_adamw.mae_rad",
                "IM monolithic, AdamW",
                m,
                Some(s),
                Some("experiment_1.im_monolithic_adamw_mae_rad"),
                "rad",
            )
        },
        {
            let (m, s) = g(&im.monolithic_relu, "joints");
            Row::new("im.monolithic_relu.mae_rad", "IM monolithic, ReLU, Adam", m, Some(s), None, "rad")
        },
        {
            let (m, s) = g(&im.pre_network, "joints");
            Row::new(
                "im.pre_network.mae_rad",
                "pre-network theta(t+1)",
                m,
                Some(s),
                Some("experiment_1.im_prenet_mae_rad"),
                "rad",
            )
        },
        {
            let (m, s) = col(1);
            Row::new(
                "im.assembly.mae_rad",
                "IM assembly (pre-network + base)",
                m,
                Some(s),
                Some("experiment_1.im_assembly_mae_rad"),
                "rad",
            )
        },
        {
            let (m, s) = col(0);
            Row::new("im.base_true_theta.mae_rad", "base IM given the true theta(t+1)", m, Some(s), None, "rad")
        },
        {
            let (m, s) = col(2);
            Row::new(
                "im.base_theta_zero.mae_rad",
                "base IM, theta(t+1) = 0",
                m,
                Some(s),
                Some("experiment_1.im_theta_zero_mae_rad"),
                "rad",
            )
        },
        {
            let (m, s) = col(3);
            Row::new(
                "im.base_theta_sampled.mae_rad",
                "base IM, theta(t+1) sampled",
                m,
                Some(s),
                Some("experiment_1.im_theta_sampled_mae_rad"),
                "rad",
            )
        },
    ];
    // The trivial forward model s(t+1) = s(t): the FM must beat it by far.
    let mut rows = rows;
    for (group, range) in data.layout.state_groups() {
        let (mut sum, mut n) = (0.0, 0usize);
        for r in 0..data.len() {
            let (s, s1) = (data.states.row(r), data.next_states.row(r));
            for c in range.clone() {
                sum += causarm_layout::feature_error(group.kind, f64::from(s1[c]), f64::from(s[c])).abs();
                n += 1;
            }
        }
        rows.push(Row::new(
            &format!("baseline.no_change.{}.mae", group.name),
            &format!("baseline s(t+1) = s(t): {}", group.name),
            sum / n.max(1) as f64,
            None,
            None,
            &group.unit,
        ));
    }
    let mut mental_rows = Vec::new();
    for head in &mental.heads {
        for k in [1usize, 5, 10] {
            if let (Some(m), Some(s)) = (head.mean.get(k - 1), head.std.get(k - 1)) {
                mental_rows.push(Row::new(
                    &format!("mental.{}.e{k}", head.group),
                    &format!("E({k}) {}", head.group),
                    *m,
                    Some(*s),
                    None,
                    &head.unit,
                ));
            }
        }
    }

    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures)?;
    let panels: Vec<LinePanel> = mental
        .heads
        .iter()
        .map(|h| LinePanel {
            title: format!("mental simulation: {}", h.group),
            x_label: "steps ahead k".into(),
            y_label: format!("MAE [{}]", h.unit),
            series: vec![Series {
                name: "E(k) ± 1 sd".into(),
                points: (0..h.mean.len()).map(|k| ((k + 1) as f64, h.mean[k], h.std[k])).collect(),
            }],
        })
        .collect();
    for ext in ["png", "svg"] {
        write_line_panels(&panels, figures.join(format!("mental_simulation.{ext}")), (560, 400))?;
    }

    let all: Vec<Row> = rows.iter().chain(&mental_rows).cloned().collect();
    let run = serde_json::json!({
        "experiment": 1, "preset": config.preset, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes,
        "fm_epochs": models.fm_train.epochs, "fm_wall_s": fm.wall_s, "im_wall_s": im.wall_s,
        "mental_windows": mental.windows, "threads": causarm_models::cpu_threads(),
    });
    write_atomic(&dir.join("metrics.json"), &metrics_json(&all, run))?;

    let mut md = String::new();
    md.push_str(&format!(
        "# Experiment 1: learning kinematics (Franka Panda, motor babbling)\n\n\
         Preset `{}`, seed {}: {} transitions from {} babbling episodes (thesis: 500,000 steps), \
         {}-fold cross-validation by episode. FM: trunk {:?}, heads {:?}, {:?}, predicting the change of \
         state: {}; {} epochs ({:.0} s for all folds). Inverse models: {} epochs (Adam), {} (AdamW), \
         pre-network {} ({:.0} s for all IM rows). Joint targets are drawn from Table 5.1's ranges and \
         clipped to the Panda's official limits, which are ~0.07 rad narrower at each end.\n\n",
        config.preset.name(),
        config.seed,
        data.len(),
        config.datagen.episodes,
        models.folds,
        models.fm.trunk,
        models.fm.head,
        models.fm.activation,
        models.fm.predict_delta,
        models.fm_train.epochs,
        fm.wall_s,
        models.im_adam_train.epochs,
        models.im_adamw_train.epochs,
        models.pre_train.epochs,
        im.wall_s,
    ));
    md.push_str("## Forward and inverse models (5-fold MAE, mean ± sd over folds)\n\n");
    md.push_str(&table(&rows));
    md.push_str(&format!(
        "\n## Mental simulation (Fig. 5.1)\n\n{} windows of {} steps from fresh babbling trajectories; E(k) = mean \
         over windows of the MAE k steps ahead (Eq. 5.2), ± its standard deviation.\n\n",
        mental.windows, mental.horizon
    ));
    md.push_str(&table(&mental_rows));
    md.push_str("\n![mental simulation](figures/mental_simulation.png)\n");
    write_atomic(&dir.join("report.md"), &md)
}
