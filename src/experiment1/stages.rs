//! Experiment 1's model stages: the FM over the folds and on all data, the inverse-model rows of
//! Table 5.2, mental simulation and the inverse-model floor. Each stage's result is saved under
//! `models/` and reused on a rerun ([`crate::pipeline`]); each training job is saved under
//! `models/jobs/`, so an interrupted stage resumes job by job.

use super::floor::{SignDecoding, sign_decoding};
use super::{Exp1Config, ImFloor, im_floor};
use crate::pipeline::{ExperimentContext, FmResults, ImVariant, Task, cached_json, fm_stage, im_fold_jobs};
use anyhow::Result;
use causarm_datagen::{MotorBabbling, RunConfig, TargetDistribution, generate};
use causarm_dataset::Dataset;
use causarm_models::{
    CvReport, ForwardModel, ImAssembly, ImKind, InverseModel, MentalSimReport, Metrics, ThetaSource, TrainReport,
    fold_data, mental_simulation,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The seed of the fresh babbling trajectories of mental simulation, from the run seed.
const MENTAL_SEED_SALT: u64 = 0x4D45_4E54_414C;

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
    /// The sign-pattern estimator's error, for data of uniform targets and capped servos.
    pub(super) decoding: Option<SignDecoding>,
}

/// The stages' inputs: those every experiment has, and experiment 1's config.
pub(super) type Context<'a> = ExperimentContext<'a, Exp1Config>;

/// Runs every stage (each reused when done before).
pub(super) fn run_stages(cx: &Context) -> Result<Results> {
    let (fm, fm_cv) = fm_stage(cx, &cx.config.models.fm, &cx.config.models.fm_train)?;
    let models = cx.run.models()?;
    let im = cached_json(&models.join("im_cv.json"), || im_stage(cx))?;
    let mental = cached_json(&models.join("mental_simulation.json"), || mental_stage(cx, &fm))?;
    let floor = cached_json(&models.join("im_floor.json"), || im_floor(cx.data, 20_000))?;
    let routine = &cx.config.routine;
    let decoding = match &routine.scene.servo {
        Some(servo) if routine.distribution == TargetDistribution::Uniform => {
            let cap_rad = servo.max_velocity_rad_s * routine.scene.step_duration_s();
            let bounds: Vec<[f64; 2]> =
                routine.min_rad.iter().zip(&routine.max_rad).map(|(&lo, &hi)| [lo, hi]).collect();
            Some(cached_json(&models.join("im_sign_decoding.json"), || {
                sign_decoding(cx.data, cap_rad, &bounds, 20_000)
            })?)
        }
        _ => None,
    };
    Ok(Results { fm: fm_cv, im, mental, floor, decoding })
}

/// The inverse models trained on every fold, in this order (the jobs' file names).
const IM_VARIANTS: [&str; 5] = ["monolithic_adam", "monolithic_adamw", "monolithic_relu", "base", "pre_network"];

fn im_stage(cx: &Context) -> Result<ImResults> {
    let m = &cx.config.models;
    let t = Instant::now();
    let relu = m.im.clone().relu();
    let variant = |v: usize, kind, config, train| ImVariant { name: IM_VARIANTS[v], kind, config, train };
    let variants = [
        variant(0, ImKind::Monolithic, &m.im, &m.im_adam_train),
        variant(1, ImKind::Monolithic, &m.im, &m.im_adamw_train),
        variant(2, ImKind::Monolithic, &relu, &m.im_adam_train),
        variant(3, ImKind::Base, &m.im, &m.base_train),
        variant(4, ImKind::PreNetwork, &m.im, &m.pre_train),
    ];
    let n = variants.len();
    let trained = im_fold_jobs(cx, &variants)?;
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
    // The run's own babbling, in short episodes (the same config as before for the default one).
    let routine = MotorBabbling { steps_per_episode: m.mental_horizon, ..cx.config.routine.clone() };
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
