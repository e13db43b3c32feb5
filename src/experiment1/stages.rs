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
    OptimizerConfig, ThetaSource, TrainConfig, TrainReport, default_device, fold_data, fold_seed, mental_simulation,
    run_jobs,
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
    /// The settings of a preset. `thesis` takes the thesis's epochs (Table 5.2; 60 for the FM).
    /// `quick` fits in about 15 minutes on 2 cores: the FM gets more epochs than the thesis's
    /// because it sees a tenth of the data, the inverse models fewer.
    pub fn for_preset(preset: crate::Preset) -> Self {
        use crate::Preset::*;
        let epochs = |smoke: usize, quick: usize, thesis: usize| match preset {
            Smoke => smoke,
            Quick => quick,
            Thesis => thesis,
        };
        let im_train = TrainConfig { epochs: epochs(2, 40, 100), ..TrainConfig::default() };
        // The thesis's AdamW(1e-3, 0.004); below the thesis preset with this crate's batches and
        // schedule, which suit the shorter runs.
        let adamw = match preset {
            Thesis => TrainConfig::thesis_im_monolithic(),
            _ => TrainConfig { optimizer: OptimizerConfig::adamw(1e-3, 0.004), ..TrainConfig::default() },
        };
        Exp1Models {
            fm: FmConfig::default(),
            fm_train: TrainConfig { epochs: epochs(2, 200, 60), ..TrainConfig::default() },
            im: ImConfig::default(),
            im_adam_train: im_train.clone(),
            im_adamw_train: TrainConfig { epochs: epochs(2, 40, 1000), ..adamw.clone() },
            base_train: im_train,
            pre_train: TrainConfig { epochs: epochs(2, 40, 4000), ..adamw },
            folds: 5,
            mental_trajectories: epochs(20, 3000, 30_000) as u64,
            mental_horizon: 10,
        }
    }
}

impl Exp1Models {
    /// Checks the settings a config file may get wrong.
    pub fn validate(&self) -> Result<()> {
        anyhow::ensure!((2..=5).contains(&self.folds), "models.folds must be 2 to 5 (the folds of a 5-fold split)");
        anyhow::ensure!(self.mental_horizon >= 1, "models.mental_horizon must be at least 1");
        anyhow::ensure!(self.mental_trajectories >= 1, "models.mental_trajectories must be at least 1");
        for (name, t) in [
            ("fm_train", &self.fm_train),
            ("im_adam_train", &self.im_adam_train),
            ("im_adamw_train", &self.im_adamw_train),
            ("base_train", &self.base_train),
            ("pre_train", &self.pre_train),
        ] {
            anyhow::ensure!(
                t.epochs >= 1 && t.batch_size >= 1,
                "models.{name}: epochs and batch_size must be at least 1"
            );
            let lr = t.optimizer.learning_rate;
            anyhow::ensure!(lr.is_finite() && lr > 0.0, "models.{name}.optimizer.learning_rate must be positive");
        }
        Ok(())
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

/// A stage's saved result, if it is there and parses.
fn load_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    let v = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    tracing::info!(path = %path.display(), "stage done before; skipped");
    Some(v)
}

/// A stage's saved result, or `make`'s, saved.
fn load_or<T: Serialize + for<'de> Deserialize<'de>>(path: &Path, make: impl FnOnce() -> Result<T>) -> Result<T> {
    match load_json(path) {
        Some(v) => Ok(v),
        None => save_json(path, make()?),
    }
}

fn save_json<T: Serialize>(path: &Path, v: T) -> Result<T> {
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
    progress: crate::Progress,
) -> Result<()> {
    let device = default_device();
    let models_dir = dir.join("models");
    std::fs::create_dir_all(&models_dir)?;
    let data = Dataset::open(dir.join("data")).context("opening the experiment's data")?.transitions()?;
    let folds = FoldSplit::five_by_episode(config.seed).folds(&data)?;
    let folds = &folds[..models.folds.min(folds.len())];

    let workers = causarm_models::cpu_threads();

    // FM: the folds and the model trained on all data, side by side.
    let fm_cv_path = models_dir.join("fm_cv.json");
    let fm_path = models_dir.join("fm.ckpt");
    let cached_cv: Option<FmResults> = load_json(&fm_cv_path);
    let cached_fm = ForwardModel::load_for(&fm_path, &data.layout, &device).ok();
    let fold_jobs = if cached_cv.is_some() { 0 } else { folds.len() };
    let jobs = fold_jobs + usize::from(cached_fm.is_none());
    let t = Instant::now();
    let epochs = models.fm_train.epochs;
    let tick = counter(progress("FM", (jobs * epochs) as u64));
    // Each finished job is saved under `models/jobs/`, so an interrupted stage resumes job by job.
    let jobs_dir = models_dir.join("jobs");
    std::fs::create_dir_all(&jobs_dir)?;
    let mut trained = run_jobs(jobs, workers, |j| -> Result<FmJob> {
        let on_epoch = |_: usize, _: f64| tick();
        if j < fold_jobs {
            let fold = &folds[j];
            let path = jobs_dir.join(format!("fm-fold{}.json", fold.index));
            if let Some((m, r)) = load_json(&path) {
                (0..epochs).for_each(|_| tick());
                return Ok(FmJob::Fold(m, r));
            }
            let (tr, te) = fold_data(&data, fold)?;
            let cfg = TrainConfig { seed: fold_seed(models.fm_train.seed, fold.index), ..models.fm_train.clone() };
            let (fm, report) = ForwardModel::train(&tr, &models.fm, &cfg, &device, &on_epoch)?;
            let (m, r) = save_json(&path, (fm.evaluate(&te)?, report))?;
            Ok(FmJob::Fold(m, r))
        } else {
            let (fm, _) = ForwardModel::train(&data, &models.fm, &models.fm_train, &device, &on_epoch)?;
            Ok(FmJob::All(Box::new(fm)))
        }
    })?;
    let fm = match cached_fm {
        Some(fm) => fm,
        None => {
            let Some(FmJob::All(fm)) = trained.pop() else { unreachable!("the last job trains on all data") };
            fm.save(&fm_path)?;
            fm.export_safetensors(models_dir.join("fm.safetensors"))?;
            *fm
        }
    };
    let fm_cv = match cached_cv {
        Some(cv) => cv,
        None => {
            let (metrics, reports) = trained
                .into_iter()
                .map(|job| match job {
                    FmJob::Fold(m, r) => (m, r),
                    FmJob::All(_) => unreachable!("fold jobs come first"),
                })
                .unzip();
            save_json(
                &fm_cv_path,
                FmResults { cv: CvReport::new(metrics, reports), wall_s: t.elapsed().as_secs_f64() },
            )?
        }
    };

    // Inverse models.
    let im = load_or(&models_dir.join("im_cv.json"), || run_ims(&models_dir, &data, folds, models, &device, progress))?;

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

    let floor = load_or(&models_dir.join("im_floor.json"), || im_floor(&data, 20_000))?;

    write_report(dir, config, models, &data, &Results { fm: fm_cv, im, mental, floor })
}

/// What the stages found, for the report.
struct Results {
    fm: FmResults,
    im: ImResults,
    mental: MentalSimReport,
    floor: ImFloor,
}

/// The inverse models trained on every fold: monolithic (Adam, AdamW, ReLU), base, pre-network.
const IM_VARIANTS: usize = 5;
const IM_VARIANT_NAMES: [&str; IM_VARIANTS] =
    ["monolithic_adam", "monolithic_adamw", "monolithic_relu", "base", "pre_network"];

fn run_ims(
    models_dir: &Path,
    data: &Transitions,
    folds: &[causarm_dataset::Fold],
    models: &Exp1Models,
    device: &causarm_models::Device,
    progress: crate::Progress,
) -> Result<ImResults> {
    let t = Instant::now();
    let relu = models.im.clone().relu();
    let variants: [(ImKind, &ImConfig, &TrainConfig); IM_VARIANTS] = [
        (ImKind::Monolithic, &models.im, &models.im_adam_train),
        (ImKind::Monolithic, &models.im, &models.im_adamw_train),
        (ImKind::Monolithic, &relu, &models.im_adam_train),
        (ImKind::Base, &models.im, &models.base_train),
        (ImKind::PreNetwork, &models.im, &models.pre_train),
    ];
    let total: usize = folds.len() * variants.iter().map(|v| v.2.epochs).sum::<usize>();
    let tick = counter(progress("IMs", total as u64));
    // One job per (fold, variant), fold-major; each trained model is kept in `models/jobs/`, so an
    // interrupted stage resumes job by job.
    let jobs_dir = models_dir.join("jobs");
    std::fs::create_dir_all(&jobs_dir)?;
    let trained = run_jobs(folds.len() * IM_VARIANTS, causarm_models::cpu_threads(), |j| -> Result<_> {
        let (fold, v) = (&folds[j / IM_VARIANTS], j % IM_VARIANTS);
        let (kind, cfg, train) = variants[v];
        let ckpt = jobs_dir.join(format!("im-{}-fold{}.ckpt", IM_VARIANT_NAMES[v], fold.index));
        let report_path = ckpt.with_extension("json");
        if let (Ok(im), Some(report)) =
            (InverseModel::load_for(&ckpt, &data.layout, device), load_json::<TrainReport>(&report_path))
        {
            (0..train.epochs).for_each(|_| tick());
            return Ok((im, report));
        }
        let (tr, _) = fold_data(data, fold)?;
        let train = TrainConfig { seed: fold_seed(train.seed, fold.index), ..train.clone() };
        let (im, report) = InverseModel::train(kind, &tr, cfg, &train, device, &|_, _| tick())?;
        im.save(&ckpt)?;
        Ok((im, save_json(&report_path, report)?))
    })?;
    let mut scored: [(Vec<Metrics>, Vec<TrainReport>); 4] = Default::default();
    let mut assembly = Vec::new();
    let mut trained = trained.into_iter();
    for fold in folds {
        let (tr, te) = fold_data(data, fold)?;
        let mut fold_models: Vec<(InverseModel, TrainReport)> = trained.by_ref().take(IM_VARIANTS).collect();
        let (pre, pre_report) = fold_models.pop().expect("the pre-network");
        let (base, _) = fold_models.pop().expect("the base IM");
        // Monolithic Adam, AdamW, ReLU, then the pre-network scored on theta(t+1).
        for (row, (im, report)) in scored.iter_mut().zip(fold_models.into_iter().chain([(pre.clone(), pre_report)])) {
            row.0.push(im.evaluate(&te)?);
            row.1.push(report);
        }
        let base_true = base.evaluate_with(&te, ThetaSource::True)?;
        let zero = base.evaluate_with(&te, ThetaSource::Zero)?;
        let sampled = base.evaluate_with(&te, ThetaSource::Sampled { pool: &tr, seed: fold.index as u64 })?;
        let assembled = ImAssembly::new(pre, base)?.evaluate(&te)?;
        assembly.push([base_true, assembled, zero, sampled]);
    }
    let [monolithic_adam, monolithic_adamw, monolithic_relu, pre_network] =
        scored.map(|(metrics, reports)| CvReport::new(metrics, reports));
    Ok(ImResults {
        monolithic_adam,
        monolithic_adamw,
        monolithic_relu,
        pre_network,
        assembly,
        wall_s: t.elapsed().as_secs_f64(),
    })
}

/// The FM stage's jobs: a fold's test metrics, or the model trained on all data.
enum FmJob {
    Fold(Metrics, TrainReport),
    All(Box<ForwardModel>),
}

/// A progress callback counting calls, for jobs that finish epochs in any order.
fn counter(bar: Box<dyn Fn(u64) + Sync>) -> impl Fn() + Sync {
    let done = std::sync::atomic::AtomicU64::new(0);
    move || bar(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1)
}

fn write_report(
    dir: &Path,
    config: &crate::ExperimentConfig,
    models: &Exp1Models,
    data: &Transitions,
    results: &Results,
) -> Result<()> {
    let Results { fm, im, mental, floor } = results;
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
                "IM monolithic, Adam (note 1)",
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
            Row::new(
                "im.base_true_theta.mae_rad",
                "base IM given the true theta(t+1) (note 1)",
                m,
                Some(s),
                Some("experiment_1.im_monolithic_adam_mae_rad"),
                "rad",
            )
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
            .baseline()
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
            .baseline()
        },
    ];
    // The trivial forward model s(t+1) = s(t): the FM must beat it by far.
    let mut rows = rows;
    rows.push(Row::new(
        "im.floor.given_state.mae_rad",
        "floor: best linear-Gaussian a(t) from theta(t) alone",
        floor.given_state,
        None,
        None,
        "rad",
    ));
    rows.push(Row::new(
        "im.floor.given_state_and_effector.mae_rad",
        "floor: best linear-Gaussian a(t) from theta(t), ef(t+1) (note 2)",
        floor.given_state_and_effector,
        None,
        None,
        "rad",
    ));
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
    let run_name = dir.file_name().and_then(|n| n.to_str()).unwrap_or("?");
    let edited = *config != crate::ExperimentConfig::new(1, config.preset, config.seed)?;
    let run = serde_json::json!({
        "experiment": 1, "run": run_name, "preset": config.preset, "preset_edited": edited, "seed": config.seed,
        "transitions": data.len(), "episodes": config.datagen.episodes,
        "fm_epochs": models.fm_train.epochs, "fm_wall_s": fm.wall_s, "im_wall_s": im.wall_s,
        "mental_windows": mental.windows, "threads": causarm_models::cpu_threads(),
    });
    write_atomic(&dir.join("metrics.json"), &metrics_json(&all, run))?;

    let mut md = String::new();
    md.push_str(&format!(
        "# Experiment 1: learning kinematics (Franka Panda, motor babbling)\n\n\
         Run `{}` (config from the `{}` preset{}), seed {}: {} transitions from {} babbling episodes (thesis: 500,000 steps), \
         {}-fold cross-validation by episode. FM: trunk {:?}, heads {:?}, {:?}, predicting the change of \
         state: {}; {} epochs ({:.0} s for all folds). Inverse models: {} epochs (Adam), {} (AdamW), \
         pre-network {} ({:.0} s for all IM rows). Joint targets are drawn from Table 5.1's ranges and \
         clipped to the Panda's official limits, which are ~0.07 rad narrower at each end.\n\n",
        run_name,
        config.preset.name(),
        if edited { ", edited" } else { "" },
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
        "\n1. Table 5.2 lists 9.594e-4 rad under \"Monolithic\" as \"Base, 100 epochs, Adam\", but the text says \
         the monolithic IM was trained with AdamW (0.0120) and that the pre-computation approach \"uses a base IM \
         trained first using Adam\". We read 9.594e-4 as that base IM, which is given the true theta(t+1), and \
         list it beside both rows.\n\
         2. The monolithic IM sees ef(t+1) (3 numbers) but must give 8 joint changes. Linearised at theta(t), \
         ef(t+1) fixes 3 directions of a(t) and leaves 4 free, so with a(t) Gaussian given theta(t) the best \
         possible MAE is {:.3e} rad ({} transitions; {:.3e} from theta(t) alone). It is an estimate, not a \
         strict bound (the actions are not exactly Gaussian nor the kinematics linear), but it says that the \
         thesis's 0.0120 implies smaller or more predictable actions than ours \
         (our mean |a(t)| is the joints' no-change error above). See `docs/metrics.md`.\n\
         3. Our pre-network predicts theta(t+1) as theta(t) plus a learned change ({}), which is the same \
         function as the monolithic IM's a(t); with the same optimiser, epochs and seed as the AdamW row, \
         its errors are then the same. The assembly adds the base IM's error on top.\n",
        floor.given_state_and_effector,
        floor.samples,
        floor.given_state,
        if models.im.residual { "`im.residual = true`" } else { "not so here: `im.residual = false`" }
    ));
    md.push_str(&format!(
        "\n## Mental simulation (Fig. 5.1)\n\n{} windows of {} steps from fresh babbling trajectories; E(k) = mean \
         over windows of the MAE k steps ahead (Eq. 5.2), ± its standard deviation.\n\n",
        mental.windows, mental.horizon
    ));
    md.push_str(&table(&mental_rows));
    md.push_str("\n![mental simulation](figures/mental_simulation.png)\n");
    write_atomic(&dir.join("report.md"), &md)
}

/// Beyond the thesis: how well *any* monolithic inverse model can do on these data, to first order.
///
/// The monolithic IM sees `[s(t), ef(t+1)]` but must output all eight joint changes. Linearised at
/// `theta(t)`, the effector change is `J a` (J: 3 x 7), so `ef(t+1)` pins down three directions of
/// the action and leaves four free. With the action modelled as Gaussian given `theta(t)` (a linear
/// regression on `theta(t)`, residual covariance `S`), the best estimate from `ef(t+1)` has the
/// posterior covariance `S - S J^T (J S J^T)^-1 J S`, and its MAE per joint is `sqrt(2/pi)` times the
/// posterior standard deviation. `given_state` is the same without `ef(t+1)`: the regression's own
/// error. Both are averaged over the eight action columns (the gripper's is 0), as the IM's MAE is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImFloor {
    /// Transitions it was computed on (every `stride`-th).
    pub samples: usize,
    /// Expected MAE (rad) of the best linear-Gaussian estimate of a(t) from theta(t) alone.
    pub given_state: f64,
    /// Expected MAE (rad) of the best linear-Gaussian estimate from theta(t) and ef(t+1).
    pub given_state_and_effector: f64,
}

/// Computes [`ImFloor`] on up to `max_samples` evenly spaced transitions of experiment-1 data.
pub fn im_floor(data: &Transitions, max_samples: usize) -> Result<ImFloor> {
    use faer::Mat;
    use faer::linalg::solvers::Solve;
    const ARM: usize = 7;
    let (joints, _) = data.layout.state_groups().next().context("experiment-1 data begin with the joints")?;
    anyhow::ensure!(
        joints.name == "joints" && data.layout.action_dim() == 8 && data.layout.state_dim() == 11,
        "the inverse-model floor needs experiment 1's layout"
    );
    anyhow::ensure!(data.len() > 4 * (ARM + 1), "too few transitions for the inverse-model floor");
    let stride = data.len().div_ceil(max_samples).max(1);
    let rows: Vec<usize> = (0..data.len()).step_by(stride).collect();
    let theta = |r: usize, j: usize| f64::from(data.states.row(r)[j]);
    let action = |r: usize, j: usize| f64::from(data.actions.row(r)[j]);

    // a(t) ~ theta(t) regression: X = [theta(t), 1], normal equations by Cholesky.
    let x = Mat::<f64>::from_fn(rows.len(), ARM + 1, |i, j| if j < ARM { theta(rows[i], j) } else { 1.0 });
    let y = Mat::<f64>::from_fn(rows.len(), ARM, |i, j| action(rows[i], j));
    let xtx = x.transpose() * &x;
    let coef = xtx
        .llt(faer::Side::Lower)
        .map_err(|_| anyhow::anyhow!("the joint configurations are degenerate (X^T X is singular)"))?
        .solve(x.transpose() * &y);
    let residual = &y - &x * &coef;
    let cov = residual.transpose() * &residual * faer::Scale(1.0 / rows.len() as f64);
    let gauss_mae = |var: f64| (2.0 / std::f64::consts::PI).sqrt() * var.max(0.0).sqrt();
    let given_state = (0..ARM).map(|j| gauss_mae(cov[(j, j)])).sum::<f64>() / 8.0;

    let mut scene = causarm_sim::Scene::new(causarm_sim::SceneConfig::panda())?;
    let mut total = 0.0;
    for &r in &rows {
        let q: Vec<f64> = (0..scene.joints().len()).map(|j| theta(r, j)).collect();
        let (jp, _) = scene.effector_jacobian(&q);
        let n = q.len();
        let jac = Mat::<f64>::from_fn(3, ARM, |i, j| jp[i * n + j]);
        let sj = &cov * jac.transpose(); // 7 x 3
        let mut jsj = &jac * &sj; // 3 x 3
        for i in 0..3 {
            jsj[(i, i)] += 1e-12;
        }
        let gain = jsj.llt(faer::Side::Lower).map_err(|_| anyhow::anyhow!("singular J S J^T"))?.solve(sj.transpose());
        let posterior = &cov - &sj * &gain;
        total += (0..ARM).map(|j| gauss_mae(posterior[(j, j)])).sum::<f64>() / 8.0;
    }
    Ok(ImFloor { samples: rows.len(), given_state, given_state_and_effector: total / rows.len() as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use causarm_dataset::Matrix;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// Experiment-1 transitions at random arm configurations with actions from `action(theta, rng)`.
    fn transitions(n: usize, action: impl Fn(&[f32], &mut rand_chacha::ChaCha8Rng) -> [f32; 7]) -> Transitions {
        let layout = causarm_layout::Layout::experiment_1();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut states, mut actions) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let theta: Vec<f32> = (0..7).map(|_| rng.random_range(-1.5..1.5f32)).collect();
            let a = action(&theta, &mut rng);
            states.extend(theta.iter().copied().chain([0.0; 4]));
            actions.extend(a.iter().copied().chain([0.0]));
        }
        let states = Matrix::new(n, 11, states).unwrap();
        Transitions {
            layout,
            next_states: states.clone(),
            states,
            actions: Matrix::new(n, 8, actions).unwrap(),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
        }
    }

    #[test]
    fn actions_that_follow_from_the_state_leave_no_floor() {
        let data = transitions(600, |theta, _| std::array::from_fn(|j| 0.1 * theta[j] - 0.02));
        let floor = im_floor(&data, 200).unwrap();
        assert_eq!(floor.samples, 200);
        assert!(floor.given_state < 1e-5 && floor.given_state_and_effector < 1e-5, "{floor:?}");
    }

    #[test]
    fn random_actions_leave_the_gaussian_mae_and_seeing_the_effector_removes_three_of_seven_directions() {
        let sigma = 0.05;
        let normal = Normal::new(0.0, sigma).unwrap();
        let data = transitions(4000, |_, rng| std::array::from_fn(|_| normal.sample(rng) as f32));
        let floor = im_floor(&data, 4000).unwrap();
        // 7 of the 8 columns vary, each with MAE sqrt(2/pi) sigma.
        let expected = (2.0 / std::f64::consts::PI).sqrt() * sigma * 7.0 / 8.0;
        assert!((floor.given_state / expected - 1.0).abs() < 0.03, "{} vs {expected}", floor.given_state);
        // The posterior variances sum to 4/7 of the prior's; their square roots average below 1.
        let ratio = floor.given_state_and_effector / floor.given_state;
        // Leverages h_ii sum to 3, so the mean of sqrt(1 - h_ii) lies in [4/7, sqrt(4/7)].
        assert!((0.55..0.78).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn the_floor_wants_experiment_1_data() {
        let mut data = transitions(100, |_, _| [0.0; 7]);
        data.layout = causarm_layout::Layout::experiment_2();
        assert!(im_floor(&data, 100).is_err());
    }
}
