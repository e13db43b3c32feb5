//! Experiment 3's model stages: the FM over the folds and on all data and the monolithic IM over
//! the folds (through the shared stages of [`crate::pipeline`]); the FM and IM of the trajectory
//! models' training split; the trajectory models ([`super::tm`]); the plans executed in the
//! simulator ([`super::planning`]). Each stage's result is saved under `models/` and reused on a
//! rerun; training jobs are saved under `models/jobs/`.

use super::config::Context;
use super::planning::{PlanResults, planning_stage};
use super::tm::{Helpers, TmData, TmResults, aided_jobs, episode_transitions, tm_data, train_tms, variant_jobs};
use crate::pipeline::{
    FmResults, ImResults, ImVariant, Task, cached_json, counter, fm_stage, im_cv, load_json, load_model, save_json,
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
    let (_fm, fm) = fm_stage(cx, &m.fm, &m.fm_train)?;
    let im = cached_json(&models.join("im_cv.json"), || {
        let variant = ImVariant { name: IM_NAME, kind: ImKind::Monolithic, config: &m.im, train: &m.im_train };
        im_cv(cx, variant, &[JOINTS, MAGNET])
    })?;
    let data = tm_data(cx)?;
    let (split, split_fm, split_im) = split_models(cx, &data)?;
    save_json(&models.join("split_models.json"), &split)?;
    let helpers = Helpers { fm: &split_fm, im: &split_im };
    let tm = cached_json(&models.join("tm.json"), || {
        let t = std::time::Instant::now();
        let variants = train_tms(cx, "TMs", &data, &variant_jobs(cx, &data)?, &helpers)?;
        let aided = train_tms(cx, "aided TMs", &data, &aided_jobs(cx, &data)?, &helpers)?;
        Ok(TmResults {
            train_episodes: data.train.len(),
            test_episodes: data.test.len(),
            test_lengths: data.test.episodes().iter().copied().zip(data.test.lengths().iter().copied()).collect(),
            too_long: data.too_long.clone(),
            variants,
            aided,
            wall_s: t.elapsed().as_secs_f64(),
        })
    })?;
    let commands = super::policy::command_model(cx, &data)?;
    let (_policy, policy) = super::policy::policy(cx, &data)?;
    let plans = cached_json(&models.join("plans.json"), || planning_stage(cx, &data, &tm, &split_im, &commands))?;
    Ok(Results { fm, im, split, tm, plans, policy, command_fit: commands.fit_report() })
}

/// The FM and IM of the trajectory models' training split, side by side, each reused when saved
/// (checkpoint and training report under `models/jobs/`).
fn split_models(cx: &Context, data: &TmData) -> Result<(SplitModels, ForwardModel, InverseModel)> {
    let m = &cx.config.models;
    let jobs = cx.run.jobs()?;
    let (fm_path, im_path) = (jobs.join("fm-tm_split.ckpt"), jobs.join("im-tm_split.ckpt"));
    let train = episode_transitions(cx.data, data.train.episodes());
    let test = episode_transitions(cx.data, data.test.episodes());
    let epochs = m.fm_train.epochs + m.im_train.epochs;
    let tick = counter((cx.progress)(&Task::new("split FM, IM", epochs as u64, "epochs")));
    let on_epoch = |_: usize, _: f64| tick();
    let (device, layout) = (cx.device, &cx.data.layout);
    enum Trained {
        Fm(Box<ForwardModel>),
        Im(Box<InverseModel>),
    }
    let trained = run_jobs(2, cpu_threads(), |j| -> Result<(Trained, TrainReport)> {
        let (ckpt, epochs) = if j == 0 { (&fm_path, m.fm_train.epochs) } else { (&im_path, m.im_train.epochs) };
        let record = ckpt.with_extension("json");
        if let Some(report) = load_json::<TrainReport>(&record)? {
            (0..epochs).for_each(|_| tick());
            let model = if j == 0 {
                load_model(ckpt, |p| ForwardModel::load_for(p, layout, device))?.map(|fm| Trained::Fm(Box::new(fm)))
            } else {
                load_model(ckpt, |p| InverseModel::load_for(p, layout, device))?.map(|im| Trained::Im(Box::new(im)))
            };
            if let Some(model) = model {
                return Ok((model, report));
            }
        }
        let (model, report) = if j == 0 {
            let (fm, r) = ForwardModel::train(&train, &m.fm, &m.fm_train, device, &on_epoch)?;
            fm.save(ckpt)?;
            (Trained::Fm(Box::new(fm)), r)
        } else {
            let (im, r) = InverseModel::train(ImKind::Monolithic, &train, &m.im, &m.im_train, device, &on_epoch)?;
            im.save(ckpt)?;
            (Trained::Im(Box::new(im)), r)
        };
        Ok((model, save_json(&record, report)?))
    })?;
    let mut it = trained.into_iter();
    let (Some((Trained::Fm(fm), fm_report)), Some((Trained::Im(im), im_report))) = (it.next(), it.next()) else {
        unreachable!("job 0 trains the FM, job 1 the IM")
    };
    let split = SplitModels {
        train_transitions: train.len(),
        test_transitions: test.len(),
        fm: fm.evaluate(&test)?,
        im: im.evaluate(&test)?,
        fm_report,
        im_report,
    };
    Ok((split, *fm, *im))
}
