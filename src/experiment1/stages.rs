//! Experiment 1's model stages: the FM over the folds and on all data, the inverse-model rows of
//! Table 5.2, mental simulation and the inverse-model floor. Each stage's result is saved under
//! `models/` and reused on a rerun ([`crate::pipeline`]); each training job is saved under
//! `models/jobs/`, so an interrupted stage resumes job by job.

use super::{Exp1Config, ImFloor, im_floor};
use crate::pipeline::{Progress, RunDir, Task, cached_json, counter, load_json, load_model, save_json};
use anyhow::Result;
use causarm_datagen::{MotorBabbling, RunConfig, generate};
use causarm_dataset::{Dataset, Fold, Transitions};
use causarm_models::{
    CvReport, Device, ForwardModel, ImAssembly, ImConfig, ImKind, InverseModel, MentalSimReport, Metrics, ThetaSource,
    TrainConfig, TrainReport, cpu_threads, fold_data, fold_seed, mental_simulation, run_jobs,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The seed of the fresh babbling trajectories of mental simulation, from the run seed.
const MENTAL_SEED_SALT: u64 = 0x4D45_4E54_414C;

/// The FM's cross-validation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct FmResults {
    pub(super) cv: CvReport,
    pub(super) wall_s: f64,
}

/// The inverse-model rows of Table 5.2 (and the thesis's baselines), each over the folds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct ImResults {
    pub(super) monolithic_adam: CvReport,
    pub(super) monolithic_adamw: CvReport,
    pub(super) monolithic_relu: CvReport,
    pub(super) pre_network: CvReport,
    /// Per fold, in [`AssemblyColumn`] order.
    pub(super) assembly: Vec<[Metrics; 4]>,
    pub(super) wall_s: f64,
}

/// The columns of [`ImResults::assembly`].
#[derive(Debug, Clone, Copy)]
pub(super) enum AssemblyColumn {
    /// The base IM given the true theta(t+1).
    BaseTrueTheta = 0,
    /// The pre-network followed by the base IM.
    Assembly = 1,
    /// The base IM given theta(t+1) = 0.
    ThetaZero = 2,
    /// The base IM given a theta(t+1) sampled from the training data.
    ThetaSampled = 3,
}

/// What the stages found, for the report.
pub(super) struct Results {
    pub(super) fm: FmResults,
    pub(super) im: ImResults,
    pub(super) mental: MentalSimReport,
    pub(super) floor: ImFloor,
}

/// The stages' shared inputs.
pub(super) struct Context<'a> {
    pub(super) run: &'a RunDir,
    pub(super) config: &'a Exp1Config,
    pub(super) data: &'a Transitions,
    pub(super) folds: &'a [Fold],
    pub(super) device: &'a Device,
    pub(super) progress: Progress<'a>,
}

/// Runs every stage (each reused when done before).
pub(super) fn run_stages(cx: &Context) -> Result<Results> {
    let (fm, fm_cv) = fm_stage(cx)?;
    let models = cx.run.models()?;
    let im = cached_json(&models.join("im_cv.json"), || im_stage(cx))?;
    let mental = cached_json(&models.join("mental_simulation.json"), || mental_stage(cx, &fm))?;
    let floor = cached_json(&models.join("im_floor.json"), || im_floor(cx.data, 20_000))?;
    Ok(Results { fm: fm_cv, im, mental, floor })
}

/// The FM stage's jobs: a fold's test metrics, or the model trained on all data.
enum FmJob {
    Fold(Metrics, TrainReport),
    All(Box<ForwardModel>),
}

/// The FM's folds and the FM trained on all data, side by side.
fn fm_stage(cx: &Context) -> Result<(ForwardModel, FmResults)> {
    let m = &cx.config.models;
    let models = cx.run.models()?;
    let jobs_dir = cx.run.jobs()?;
    let cv_path = models.join("fm_cv.json");
    let fm_path = models.join("fm.ckpt");
    let cached_cv: Option<FmResults> = load_json(&cv_path)?;
    let cached_fm = load_model(&fm_path, |p| ForwardModel::load_for(p, &cx.data.layout, cx.device))?;
    let fold_jobs = if cached_cv.is_some() { 0 } else { cx.folds.len() };
    let jobs = fold_jobs + usize::from(cached_fm.is_none());
    let t = Instant::now();
    let epochs = m.fm_train.epochs;
    let tick = counter((cx.progress)(&Task::new("FM", (jobs * epochs) as u64, "epochs")));
    let mut trained = run_jobs(jobs, cpu_threads(), |j| -> Result<FmJob> {
        let on_epoch = |_: usize, _: f64| tick();
        if j < fold_jobs {
            let fold = &cx.folds[j];
            let path = jobs_dir.join(format!("fm-fold{}.json", fold.index));
            if let Some((metrics, report)) = load_json(&path)? {
                (0..epochs).for_each(|_| tick());
                return Ok(FmJob::Fold(metrics, report));
            }
            let (tr, te) = fold_data(cx.data, fold)?;
            let train = TrainConfig { seed: fold_seed(m.fm_train.seed, fold.index), ..m.fm_train.clone() };
            let (fm, report) = ForwardModel::train(&tr, &m.fm, &train, cx.device, &on_epoch)?;
            let (metrics, report) = save_json(&path, (fm.evaluate(&te)?, report))?;
            Ok(FmJob::Fold(metrics, report))
        } else {
            let (fm, _) = ForwardModel::train(cx.data, &m.fm, &m.fm_train, cx.device, &on_epoch)?;
            Ok(FmJob::All(Box::new(fm)))
        }
    })?;
    let fm = match cached_fm {
        Some(fm) => fm,
        None => {
            let Some(FmJob::All(fm)) = trained.pop() else { unreachable!("the last job trains on all data") };
            fm.save(&fm_path)?;
            fm.export_safetensors(models.join("fm.safetensors"))?;
            *fm
        }
    };
    let cv = match cached_cv {
        Some(cv) => cv,
        None => {
            let (metrics, reports) = trained
                .into_iter()
                .map(|job| match job {
                    FmJob::Fold(m, r) => (m, r),
                    FmJob::All(_) => unreachable!("fold jobs come first"),
                })
                .unzip();
            save_json(&cv_path, FmResults { cv: CvReport::new(metrics, reports), wall_s: t.elapsed().as_secs_f64() })?
        }
    };
    Ok((fm, cv))
}

/// The inverse models trained on every fold, in this order (the jobs' file names).
const IM_VARIANTS: [&str; 5] = ["monolithic_adam", "monolithic_adamw", "monolithic_relu", "base", "pre_network"];

fn im_stage(cx: &Context) -> Result<ImResults> {
    let m = &cx.config.models;
    let t = Instant::now();
    let relu = m.im.clone().relu();
    let variants: [(ImKind, &ImConfig, &TrainConfig); IM_VARIANTS.len()] = [
        (ImKind::Monolithic, &m.im, &m.im_adam_train),
        (ImKind::Monolithic, &m.im, &m.im_adamw_train),
        (ImKind::Monolithic, &relu, &m.im_adam_train),
        (ImKind::Base, &m.im, &m.base_train),
        (ImKind::PreNetwork, &m.im, &m.pre_train),
    ];
    let n = IM_VARIANTS.len();
    let total: usize = cx.folds.len() * variants.iter().map(|v| v.2.epochs).sum::<usize>();
    let tick = counter((cx.progress)(&Task::new("IMs", total as u64, "epochs")));
    let jobs_dir = cx.run.jobs()?;
    // One job per (fold, variant), fold-major.
    let trained = run_jobs(cx.folds.len() * n, cpu_threads(), |j| -> Result<_> {
        let (fold, v) = (&cx.folds[j / n], j % n);
        let (kind, im_config, train) = variants[v];
        let ckpt = jobs_dir.join(format!("im-{}-fold{}.ckpt", IM_VARIANTS[v], fold.index));
        let report_path = ckpt.with_extension("json");
        let cached_im = load_model(&ckpt, |p| InverseModel::load_for(p, &cx.data.layout, cx.device))?;
        if let (Some(im), Some(report)) = (cached_im, load_json::<TrainReport>(&report_path)?) {
            (0..train.epochs).for_each(|_| tick());
            return Ok((im, report));
        }
        let (tr, _) = fold_data(cx.data, fold)?;
        let train = TrainConfig { seed: fold_seed(train.seed, fold.index), ..train.clone() };
        let (im, report) = InverseModel::train(kind, &tr, im_config, &train, cx.device, &|_, _| tick())?;
        im.save(&ckpt)?;
        Ok((im, save_json(&report_path, report)?))
    })?;
    let mut scored: [(Vec<Metrics>, Vec<TrainReport>); 4] = Default::default();
    let mut assembly = Vec::new();
    let mut trained = trained.into_iter();
    for fold in cx.folds {
        let (tr, te) = fold_data(cx.data, fold)?;
        let mut fold_models: Vec<(InverseModel, TrainReport)> = trained.by_ref().take(n).collect();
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

/// Mental simulation on fresh babbling trajectories of `mental_horizon` steps.
fn mental_stage(cx: &Context, fm: &ForwardModel) -> Result<MentalSimReport> {
    let m = &cx.config.models;
    let routine = MotorBabbling { steps_per_episode: m.mental_horizon, ..MotorBabbling::default() };
    let run = RunConfig {
        episodes: m.mental_trajectories,
        episodes_per_shard: m.mental_trajectories.min(5000),
        seed: cx.config.seed ^ MENTAL_SEED_SALT,
    };
    let dir = cx.run.join("data-mental");
    let bar = (cx.progress)(&Task::new("mental", run.episodes, "episodes"));
    generate(&routine, &dir, &run, &*bar)?;
    let trajectories = Dataset::open(&dir)?.trajectories()?;
    Ok(mental_simulation(fm, &trajectories, m.mental_horizon, 1)?)
}
