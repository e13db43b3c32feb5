//! Experiment 1's model stages: the FM over the folds and on all data, the inverse-model rows of
//! Table 5.2, mental simulation and the inverse-model floor. Each stage's result is saved under
//! `models/` and reused on a rerun ([`crate::pipeline`]); each training job is saved under
//! `models/jobs/`, so an interrupted stage resumes job by job.

use super::floor::{SignDecoding, sign_decoding};
use super::{Exp1Config, ImFloor, im_floor};
use crate::jobs::{self, Cost, Graph, Job, entered};
use crate::pipeline::{
    ExperimentContext, FM_ALL_JOB, FM_JOB, FmResults, IM_JOB, ImVariant, Task, cached_job, fm_graph, fm_stage,
    im_fold_jobs, im_graph, load_model, wanted_job,
};
use anyhow::{Context as _, Result};
use causarm_datagen::{MotorBabbling, RunConfig, TargetDistribution, generate};
use causarm_dataset::Dataset;
use causarm_models::{
    CvReport, ForwardModel, ImAssembly, ImKind, InverseModel, MentalSimReport, Metrics, ThetaSource, TrainReport,
    fold_data, mental_simulation,
};
use serde::{Deserialize, Serialize};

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
    let models = cx.run.models()?;
    let s = cx.scope;
    // As one job of the run, the walk enters only the stages that job is or needs.
    let fm = s.wants(FM_JOB).then(|| fm_stage(cx, &cx.config.models.fm, &cx.config.models.fm_train)).transpose()?;
    let im = wanted_job(s, IM_JOB, &models.join("im_cv.json"), || im_stage(cx))?;
    let mental = wanted_job(s, MENTAL_JOB, &models.join("mental_simulation.json"), || mental_stage(cx))?;
    let floor = wanted_job(s, FLOOR_JOB, &models.join("im_floor.json"), || im_floor(cx.data, 20_000))?;
    let routine = &cx.config.routine;
    let decoding = match sign_decoding_cap(cx.config) {
        Some(cap_rad) if s.wants(DECODING_JOB) => {
            let bounds: Vec<[f64; 2]> =
                routine.min_rad.iter().zip(&routine.max_rad).map(|(&lo, &hi)| [lo, hi]).collect();
            Some(cached_job(s, DECODING_JOB, &models.join("im_sign_decoding.json"), || {
                sign_decoding(cx.data, cap_rad, &bounds, 20_000)
            })?)
        }
        _ => None,
    };
    Ok(Results {
        fm: entered(fm, FM_JOB)?.1,
        im: entered(im, IM_JOB)?,
        mental: entered(mental, MENTAL_JOB)?,
        floor: entered(floor, FLOOR_JOB)?,
        decoding,
    })
}

/// The servo's cap per step (rad) when the sign-pattern estimator applies: data of uniform
/// targets and capped servos.
fn sign_decoding_cap(config: &super::Exp1Config) -> Option<f64> {
    let routine = &config.routine;
    match &routine.scene.servo {
        Some(servo) if routine.distribution == TargetDistribution::Uniform => {
            Some(servo.max_velocity_rad_s * routine.scene.step_duration_s())
        }
        _ => None,
    }
}

const MENTAL_JOB: &str = "mental";
const FLOOR_JOB: &str = "floor";
const DECODING_JOB: &str = "sign_decoding";

/// The stages' jobs and what each waits for.
pub(super) fn graph(g: &mut Graph, config: &super::Exp1Config) {
    let m = &config.models;
    let layout = causarm_layout::Layout::experiment_1();
    let rows = (config.datagen.episodes as usize * config.routine.steps_per_episode) * 4 / 5;
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let data = [jobs::DATA_MERGE.to_owned()];
    let fm_params = jobs::fm_params(&m.fm.trunk, &m.fm.head, sd + ad, sd, layout.state_groups().count());
    fm_graph(g, m.folds, Cost::REFERENCE.train(m.fm_train.epochs, rows, fm_params), &data);
    let im_params = jobs::dense_params(sd * 2, &m.im.hidden, ad);
    let trains = [&m.im_adam_train, &m.im_adamw_train, &m.im_adam_train, &m.base_train, &m.pre_train];
    im_graph(g, m.folds, &IM_VARIANTS, |v| Cost::REFERENCE.train(trains[v].epochs, rows, im_params), &data);
    let mental = Cost::REFERENCE.sim(m.mental_trajectories * m.mental_horizon as u64);
    let files = ["models/mental_simulation.json".into(), "data-mental/".into()];
    g.add("mental", vec![Job::new(MENTAL_JOB, &files, mental)], &[FM_ALL_JOB.to_owned()]);
    g.add("floor", vec![Job::new(FLOOR_JOB, &["models/im_floor.json".into()], 10.0)], &data);
    if sign_decoding_cap(config).is_some() {
        g.add("floor", vec![Job::new(DECODING_JOB, &["models/im_sign_decoding.json".into()], 10.0)], &data);
    }
}

/// The inverse models trained on every fold, in this order (the jobs' file names).
const IM_VARIANTS: [&str; 5] = ["monolithic_adam", "monolithic_adamw", "monolithic_relu", "base", "pre_network"];

fn im_stage(cx: &Context) -> Result<ImResults> {
    let m = &cx.config.models;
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
    let trained = im_fold_jobs(cx, IM_JOB, &variants)?;
    let wall_s = trained.iter().map(|(_, r)| r.wall_s).sum();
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
    Ok(ImResults { monolithic_adam, monolithic_adamw, monolithic_relu, pre_network, assembly, wall_s })
}

/// Mental simulation on fresh babbling trajectories of `mental_horizon` steps.
fn mental_stage(cx: &Context) -> Result<MentalSimReport> {
    let m = &cx.config.models;
    let path = cx.run.models()?.join("fm.ckpt");
    let fm = load_model(&path, |p| ForwardModel::load_for(p, &cx.data.layout, cx.device))?
        .with_context(|| format!("{} is missing: the job {FM_ALL_JOB} makes it", path.display()))?;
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
    Ok(mental_simulation(&fm, &trajectories, m.mental_horizon, 1)?)
}
