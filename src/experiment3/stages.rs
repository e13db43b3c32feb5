//! Experiment 3's model stages: the FM over the folds and on all data and the monolithic IM over
//! the folds (through the shared stages of [`crate::pipeline`]); the FM and IM of the trajectory
//! models' training split; the trajectory models ([`super::tm`]); the plans executed in the
//! simulator ([`super::planning`]). Each stage's result is saved under `models/` and reused on a
//! rerun; training jobs are saved under `models/jobs/`.

use super::config::Context;
use super::planning::{PLANS_JOB, PlanResults, planning_stage};
use super::policy::COMMANDS_JOB;
use super::tm::{
    Helpers, TM_JOB, TmData, TmResults, aided_jobs, episode_transitions, tm_data, train_tms, variant_jobs,
};
use crate::jobs::{self, Cost, Graph, Job, entered};
use crate::pipeline::{
    FM_JOB, FmResults, IM_JOB, ImResults, ImVariant, Job as ModelJob, Task, cached_job, counter, fm_graph, fm_stage,
    im_cv, im_graph, wanted_job,
};
use anyhow::Result;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_models::{ForwardModel, ImKind, InverseModel, Metrics, TrainReport, cpu_threads, run_jobs};
use serde::{Deserialize, Serialize};

/// The monolithic IM's name in its jobs' files.
const IM_NAME: &str = "monolithic_adamw";

/// The FM and IM trained on the trajectory models' training episodes, tested on their test
/// episodes (`models/split_models.json`, written for the reader; checkpoints and training reports
/// `models/jobs/{fm,im}-tm_split.{ckpt,json}`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct SplitModels {
    pub(super) train_transitions: usize,
    pub(super) test_transitions: usize,
    pub(super) fm: Metrics,
    pub(super) im: Metrics,
    pub(super) fm_report: TrainReport,
    pub(super) im_report: TrainReport,
}

/// What the stages found, for the report.
pub(super) struct Results {
    pub(super) fm: FmResults,
    pub(super) im: ImResults,
    pub(super) split: SplitModels,
    pub(super) tm: TmResults,
    pub(super) plans: PlanResults,
    pub(super) policy: super::policy::PolicyRecord,
    pub(super) command_fit: causarm_plan::CommandFit,
}

/// Runs every stage (each reused when done before).
pub(super) fn run_stages(cx: &Context) -> Result<Results> {
    let m = &cx.config.models;
    let models = cx.run.models()?;
    let s = cx.scope;
    // As one job of the run, the walk enters only the stages that job is or needs.
    let fm = s.wants(FM_JOB).then(|| fm_stage(cx, &m.fm, &m.fm_train)).transpose()?;
    let im = wanted_job(s, IM_JOB, &models.join("im_cv.json"), || {
        let variant = ImVariant { name: IM_NAME, kind: ImKind::Monolithic, config: &m.im, train: &m.im_train };
        im_cv(cx, variant, &[JOINTS, MAGNET])
    })?;
    let data = tm_data(cx)?;
    let split_ids = [SPLIT_JOB, SPLIT_JOBS[0], SPLIT_JOBS[1]].map(str::to_owned);
    let split = s.wants_any(&split_ids).then(|| split_models(cx, &data)).transpose()?;
    let tm = wanted_job(s, TM_JOB, &models.join("tm.json"), || {
        let (_, split_fm, split_im) = entered(split.as_ref(), SPLIT_JOB)?;
        let helpers = Helpers { fm: split_fm, im: split_im };
        let variants = train_tms(cx, "TMs", &data, &variant_jobs(cx, &data)?, &helpers)?;
        let aided = train_tms(cx, "aided TMs", &data, &aided_jobs(cx, &data)?, &helpers)?;
        let wall_s = variants.iter().chain(&aided).map(|r| r.report.wall_s).sum();
        Ok(TmResults {
            train_episodes: data.train.len(),
            test_episodes: data.test.len(),
            test_lengths: data.test.episodes().iter().copied().zip(data.test.lengths().iter().copied()).collect(),
            too_long: data.too_long.clone(),
            variants,
            aided,
            wall_s,
        })
    })?;
    let commands = s.wants(COMMANDS_JOB).then(|| super::policy::command_model(cx, &data)).transpose()?;
    let policy_ids = super::policy::job_ids(cx.config);
    let policy = s.wants_any(&policy_ids).then(|| super::policy::policy(cx, &data)).transpose()?;
    let plans = wanted_job(s, PLANS_JOB, &models.join("plans.json"), || {
        let tm = entered(tm.as_ref(), TM_JOB)?;
        let split_im = &entered(split.as_ref(), SPLIT_JOB)?.2;
        planning_stage(cx, &data, tm, split_im, entered(commands.as_ref(), COMMANDS_JOB)?)
    })?;
    let commands = entered(commands, COMMANDS_JOB)?;
    Ok(Results {
        fm: entered(fm, FM_JOB)?.1,
        im: entered(im, IM_JOB)?,
        split: entered(split, SPLIT_JOB)?.0,
        tm: entered(tm, TM_JOB)?,
        plans: entered(plans, PLANS_JOB)?,
        policy: entered(policy, "policy")?.1,
        command_fit: commands.fit_report(),
    })
}

/// The FM and IM of the split (`models/split_models.json`), which hold their two jobs.
const SPLIT_JOB: &str = "split";
const SPLIT_JOBS: [&str; 2] = ["split/fm", "split/im"];

/// The stages' jobs and what each waits for.
pub(super) fn graph(g: &mut Graph, config: &super::Exp3Config) {
    let m = &config.models;
    let layout = causarm_layout::Layout::experiment_3();
    let rows = config.datagen.episodes as usize * 35 * 4 / 5;
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let data = [jobs::DATA_MERGE.to_owned()];
    let fm_params = jobs::fm_params(&m.fm.trunk, &m.fm.head, sd + ad, sd, layout.state_groups().count());
    let fm_cost = Cost::REFERENCE.train(m.fm_train.epochs, rows, fm_params);
    fm_graph(g, m.folds, fm_cost, &data);
    let im_cost = Cost::REFERENCE.train(m.im_train.epochs, rows, jobs::dense_params(2 * sd, &m.im.hidden, ad));
    im_graph(g, m.folds, &[IM_NAME], |_| im_cost, &data);
    let split_files =
        |kind: &str| [format!("models/jobs/{kind}-tm_split.ckpt"), format!("models/jobs/{kind}-tm_split.json")];
    let jobs = vec![
        Job::new(SPLIT_JOBS[0], &split_files("fm"), fm_cost),
        Job::new(SPLIT_JOBS[1], &split_files("im"), im_cost),
    ];
    let split = g.add("split", jobs, &data);
    g.add("split", vec![Job::new(SPLIT_JOB, &["models/split_models.json".into()], 1.0)], &split);
    let tm = super::tm::graph(g, config, rows / 35, &[SPLIT_JOB.to_owned()]);
    let commands = [COMMANDS_JOB.to_owned()];
    g.add("policy", vec![Job::new(COMMANDS_JOB, &["models/jobs/command_model.json".into()], 5.0)], &data);
    let policy = super::policy::graph(g, config, rows, &data);
    let before_plans = [tm, SPLIT_JOB.to_owned(), policy].into_iter().chain(commands).collect::<Vec<_>>();
    super::planning::graph(g, config, &before_plans);
}

/// The FM and IM of the trajectory models' training split, side by side, each reused when saved
/// (checkpoint and training report under `models/jobs/`), and their test errors
/// (`models/split_models.json`).
fn split_models(cx: &Context, data: &TmData) -> Result<(SplitModels, ForwardModel, InverseModel)> {
    let m = &cx.config.models;
    let jobs = cx.run.jobs()?;
    let (fm_job, im_job) = (ModelJob::new(&jobs, "fm-tm_split"), ModelJob::new(&jobs, "im-tm_split"));
    let train = episode_transitions(cx.data, data.train.episodes());
    let ids = SPLIT_JOBS.map(str::to_owned);
    let done = [fm_job.is_done(), im_job.is_done()];
    let todo = cx.scope.select(&ids, &done)?;
    let epochs: usize = todo.iter().map(|&j| if j == 0 { m.fm_train.epochs } else { m.im_train.epochs }).sum();
    let tick = counter((cx.progress)(&Task::new("split FM, IM", epochs as u64, "epochs")));
    let on_epoch = |_: usize, _: f64| tick();
    let (device, layout) = (cx.device, &cx.data.layout);
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        if todo[k] == 0 {
            let (fm, r) = ForwardModel::train(&train, &m.fm, &m.fm_train, device, &on_epoch)?;
            fm_job.finish(|p| Ok(fm.save(p)?), r)?;
        } else {
            let (im, r) = InverseModel::train(ImKind::Monolithic, &train, &m.im, &m.im_train, device, &on_epoch)?;
            im_job.finish(|p| Ok(im.save(p)?), r)?;
        }
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    let (fm, fm_report): (ForwardModel, TrainReport) = fm_job.load(|p| ForwardModel::load_for(p, layout, device))?;
    let (im, im_report): (InverseModel, TrainReport) = im_job.load(|p| InverseModel::load_for(p, layout, device))?;
    let split = cached_job(cx.scope, SPLIT_JOB, &cx.run.models()?.join("split_models.json"), || {
        let test = episode_transitions(cx.data, data.test.episodes());
        Ok(SplitModels {
            train_transitions: train.len(),
            test_transitions: test.len(),
            fm: fm.evaluate(&test)?,
            im: im.evaluate(&test)?,
            fm_report,
            im_report,
        })
    })?;
    Ok((split, fm, im))
}
