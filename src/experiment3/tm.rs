//! The trajectory models: the 80:20 split by episode, the variants of Table 5.5 side by side,
//! and L_TM^(I) against the FM/IM-aided L_TM^(II) on shares of the training split. Every model
//! is a job of its own (`models/jobs/tm-<name>.ckpt`, `.safetensors` and `.json`), reused on a
//! rerun, so an interrupted stage resumes model by model.

use super::Exp3Config;
use super::config::Context;
use crate::jobs::{Cost, Graph, Job};
use crate::pipeline::{Job as ModelJob, RunDir, Task, counter};
use anyhow::{Context as _, Result, ensure};
use causarm_dataset::{Dataset, Transitions};
use causarm_models::{
    Device, ForwardModel, InverseModel, TmConfig, TmMetrics, TrainConfig, TrainReport, TrajectoryModel, TrajectorySet,
    cpu_threads, run_jobs,
};
use serde::{Deserialize, Serialize};

/// The episodes of the trajectory models: the first `1 - test_share` by id train, the rest test
/// (the thesis's code split them so); episodes longer than `L` are left out of both.
pub(super) struct TmData {
    pub(super) train: TrajectorySet,
    pub(super) test: TrajectorySet,
    /// Episodes left out as longer than `L`: `(id, steps)`.
    pub(super) too_long: Vec<(u64, usize)>,
}

/// The split the trajectory models, the FM and IM they lean on, and the planner share.
pub(super) fn tm_data(cx: &Context) -> Result<TmData> {
    let s = &cx.config.models.tm;
    let dataset = Dataset::open(cx.run.data()).context("opening the experiment's data")?;
    let mut trajectories = dataset.trajectories()?;
    trajectories.sort_by_key(|t| t.episode);
    let (kept, long): (Vec<_>, Vec<_>) = trajectories.into_iter().partition(|t| t.actions.rows() <= s.steps);
    let too_long: Vec<(u64, usize)> = long.iter().map(|t| (t.episode, t.actions.rows())).collect();
    let n = kept.len();
    let n_test = ((n as f64 * s.test_share).round() as usize).clamp(usize::from(n > 1), n.saturating_sub(1));
    ensure!(
        n >= 2 && n_test >= 1,
        "the trajectory models need at least 2 episodes of at most models.tm.steps = {} steps; the data have {n}",
        s.steps
    );
    let layout = dataset.layout();
    let (train, test) = kept.split_at(n - n_test);
    Ok(TmData {
        train: TrajectorySet::from_trajectories(layout, train, s.steps)?,
        test: TrajectorySet::from_trajectories(layout, test, s.steps)?,
        too_long,
    })
}

/// The transitions of the given episodes (the trajectory models' training episodes are what the
/// FM and IM of the aided loss and the planner train on, so no test episode is ever seen).
pub(super) fn episode_transitions(data: &Transitions, episodes: &[u64]) -> Transitions {
    let wanted: std::collections::HashSet<u64> = episodes.iter().copied().collect();
    let rows: Vec<usize> = (0..data.len()).filter(|&r| wanted.contains(&data.episode[r])).collect();
    data.select(&rows)
}

/// The trajectory models' split and every model trained on it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct TmResults {
    pub(super) train_episodes: usize,
    pub(super) test_episodes: usize,
    /// Each test episode's id and steps `T`.
    pub(super) test_lengths: Vec<(u64, usize)>,
    /// Episodes left out as longer than `L`: `(id, steps)`.
    pub(super) too_long: Vec<(u64, usize)>,
    /// Table 5.5's variants, in the config's order.
    pub(super) variants: Vec<TmRun>,
    /// The aided study: for each share, L_TM^(I) then L_TM^(II).
    pub(super) aided: Vec<TmRun>,
    pub(super) wall_s: f64,
}

/// Which loss a trajectory model is trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum TmLoss {
    /// L_TM^(I) (Eq. 4.11).
    Elementwise,
    /// The first epoch on L_TM^(I), then L_TM^(II) (Alg. 4.2, Eq. 4.12).
    Aided,
}

impl TmLoss {
    pub(super) fn label(self) -> &'static str {
        match self {
            TmLoss::Elementwise => "L_TM^(I)",
            TmLoss::Aided => "L_TM^(II)",
        }
    }
}

/// One trajectory model to train: its name (in the job files), Table 5.5 variant, loss and
/// training episodes.
#[derive(Debug, Clone)]
pub(super) struct TmJob {
    pub(super) name: String,
    pub(super) variant: usize,
    pub(super) config: TmConfig,
    pub(super) train: TrainConfig,
    pub(super) loss: TmLoss,
    /// Train on the first this many training episodes.
    pub(super) episodes: usize,
}

/// A trained trajectory model's record (`models/jobs/tm-<name>.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct TmRun {
    pub(super) name: String,
    pub(super) variant: usize,
    pub(super) config: TmConfig,
    pub(super) loss: TmLoss,
    pub(super) train_episodes: usize,
    pub(super) report: TrainReport,
    /// Errors on the test split.
    pub(super) test: TmMetrics,
    /// L_TM^(II) of its plans for the test split, through the FM and IM of the training split.
    pub(super) test_aided_loss: f64,
    /// Trainable parameters.
    pub(super) params: usize,
}

/// What the jobs read on the worker threads: the stage context without its progress callback.
#[derive(Debug, Clone, Copy)]
pub(super) struct Env<'a> {
    pub(super) run: &'a RunDir,
    pub(super) data: &'a Transitions,
    pub(super) device: &'a Device,
    pub(super) config: &'a Exp3Config,
}

impl<'a> Env<'a> {
    pub(super) fn new(cx: &'a Context) -> Self {
        Env { run: cx.run, data: cx.data, device: cx.device, config: cx.config }
    }
}

/// The files of a trajectory model job: `models/jobs/tm-<name>.ckpt` and its record.
fn tm_job_files(env: Env, name: &str) -> Result<ModelJob> {
    Ok(ModelJob::new(&env.run.jobs()?, &format!("tm-{name}")))
}

/// A trajectory model trained before, checked against the run's layout and `L`.
pub(super) fn load_tm(env: Env, name: &str) -> Result<TrajectoryModel> {
    let steps = env.config.models.tm.steps;
    let (tm, _): (TrajectoryModel, serde_json::Value) =
        tm_job_files(env, name)?.load(|p| TrajectoryModel::load_for(p, &env.data.layout, steps, env.device))?;
    Ok(tm)
}

/// The FM and IM the aided loss and the planner use (trained on the training split).
pub(super) struct Helpers<'a> {
    pub(super) fm: &'a ForwardModel,
    pub(super) im: &'a InverseModel,
}

/// Trains the jobs side by side (largest first), each reused when its checkpoint and record
/// exist; returns the records in job order.
pub(super) fn train_tms(
    cx: &Context,
    task: &str,
    data: &TmData,
    jobs: &[TmJob],
    helpers: &Helpers,
) -> Result<Vec<TmRun>> {
    let env = Env::new(cx);
    let files = |job: &TmJob| -> Result<ModelJob> { tm_job_files(env, &job.name) };
    let ids: Vec<String> = jobs.iter().map(|j| tm_job(&j.name)).collect();
    if !cx.scope.wants_any(&ids) {
        // One job of the run, which needs none of these.
        return Ok(Vec::new());
    }
    let done = jobs.iter().map(|j| Ok(files(j)?.is_done())).collect::<Result<Vec<bool>>>()?;
    let mut todo = cx.scope.select(&ids, &done)?;
    let total: usize = todo.iter().map(|&j| jobs[j].train.epochs).sum();
    let tick = counter((cx.progress)(&Task::new(task, total as u64, "epochs")));
    // The costliest first, so that the last job to start is a short one.
    let cost = |j: &TmJob| j.config.layers * j.config.units * j.episodes * j.train.epochs;
    todo.sort_by_key(|&i| std::cmp::Reverse(cost(&jobs[i])));
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        let job = &jobs[todo[k]];
        let subset = data.train.select(&(0..job.episodes.min(data.train.len())).collect::<Vec<_>>())?;
        let on_epoch = |_: usize, _: f64| tick();
        let aid = match job.loss {
            TmLoss::Elementwise => None,
            TmLoss::Aided => Some((helpers.fm, helpers.im)),
        };
        // The test split is watched after every epoch (the report's test curves), never trained
        // or stopped on.
        let (tm, report) =
            TrajectoryModel::train_watched(&subset, &data.test, &job.config, &job.train, aid, env.device, &on_epoch)?;
        let run = TmRun {
            name: job.name.clone(),
            variant: job.variant,
            config: job.config.clone(),
            loss: job.loss,
            train_episodes: subset.len(),
            report,
            test: tm.evaluate(&data.test)?,
            test_aided_loss: tm.aided_loss(&data.test, helpers.fm, helpers.im)?,
            params: tm.flat_weights().len(),
        };
        let job = files(job)?;
        let save = |p: &std::path::Path| -> Result<()> {
            tm.save(p)?;
            Ok(tm.export_safetensors(job.beside("safetensors"))?)
        };
        job.finish(save, run)?;
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    let steps = env.config.models.tm.steps;
    jobs.iter()
        .map(|job| {
            let (_, run): (TrajectoryModel, TmRun) =
                files(job)?.load(|p| TrajectoryModel::load_for(p, &env.data.layout, steps, env.device))?;
            Ok(run)
        })
        .collect()
}

/// The jobs of Table 5.5: every configured variant on the whole training split, L_TM^(I).
pub(super) fn variant_jobs(cx: &Context, data: &TmData) -> Result<Vec<TmJob>> {
    let s = &cx.config.models.tm;
    s.variants
        .iter()
        .map(|&v| {
            Ok(TmJob {
                name: format!("v{v}"),
                variant: v,
                config: s.variant(v)?,
                train: s.train_of(v),
                loss: TmLoss::Elementwise,
                episodes: data.train.len(),
            })
        })
        .collect()
}

/// The jobs of the aided study: the variant on each share of the training split, on both losses.
/// A job identical to one of Table 5.5's (L_TM^(I), all episodes, the same training) is not
/// repeated: it is returned by name (`v<n>`) and trained there.
pub(super) fn aided_jobs(cx: &Context, data: &TmData) -> Result<Vec<TmJob>> {
    let (s, a) = (&cx.config.models.tm, &cx.config.models.aided);
    let config = s.variant(a.variant)?;
    Ok(aided_names(cx.config)
        .into_iter()
        .map(|(f, loss, name)| TmJob {
            name,
            variant: a.variant,
            config: config.clone(),
            train: a.train.clone(),
            loss,
            episodes: ((f * data.train.len() as f64).round() as usize).max(1),
        })
        .collect())
}

/// The aided study's jobs by share of the training split, loss and name: a job identical to one of
/// Table 5.5's (L_TM^(I) on the whole split, the same training) is named as that one (`v<n>`).
pub(super) fn aided_names(config: &Exp3Config) -> Vec<(f64, TmLoss, String)> {
    let (s, a) = (&config.models.tm, &config.models.aided);
    let mut names = Vec::new();
    for &f in &a.fractions {
        for loss in [TmLoss::Elementwise, TmLoss::Aided] {
            let same_as_table = loss == TmLoss::Elementwise
                && f >= 1.0
                && a.train == s.train_of(a.variant)
                && s.variants.contains(&a.variant);
            let name = if same_as_table {
                format!("v{}", a.variant)
            } else {
                let tag = if loss == TmLoss::Aided { "aided" } else { "elementwise" };
                format!("v{}-{tag}-{f}", a.variant)
            };
            names.push((f, loss, name));
        }
    }
    names
}

/// The job id of the trajectory model `name`.
pub(super) fn tm_job(name: &str) -> String {
    format!("{TM_JOB}/{name}")
}

/// The trajectory models' record (`models/tm.json`), which holds every trajectory model's job.
pub(super) const TM_JOB: &str = "tm";

/// The trajectory models' jobs (Table 5.5's variants, then the aided study's others) and their
/// record, for the run's graph; `train_episodes` estimates the training split.
pub(super) fn graph(g: &mut Graph, config: &Exp3Config, train_episodes: usize, after: &[String]) -> String {
    let (s, a) = (&config.models.tm, &config.models.aided);
    let inputs = 2 * causarm_layout::Layout::experiment_3().state_dim();
    let cost = |v: usize, epochs: usize, share: f64| {
        let Ok(c) = s.variant(v) else { return 0.0 };
        let params = c.layers * 4 * c.units * (c.units + inputs);
        let rows = (share * train_episodes as f64) as usize * c.steps;
        Cost::REFERENCE.recurrent_factor * Cost::REFERENCE.train(epochs, rows, params)
    };
    let files = |name: &str| ["ckpt", "safetensors", "json"].map(|e| format!("models/jobs/tm-{name}.{e}")).to_vec();
    let table: Vec<String> = s.variants.iter().map(|v| format!("v{v}")).collect();
    let jobs = s
        .variants
        .iter()
        .map(|&v| Job::new(tm_job(&format!("v{v}")), &files(&format!("v{v}")), cost(v, s.train_of(v).epochs, 1.0)));
    let mut ids = g.add("tm", jobs.collect(), after);
    let aided = aided_names(config)
        .into_iter()
        .filter(|(_, _, name)| !table.contains(name))
        .map(|(f, loss, name)| {
            // The aided loss runs the frozen FM and IM too: about twice the time (quick preset).
            let factor = if loss == TmLoss::Aided { 2.0 } else { 1.0 };
            Job::new(tm_job(&name), &files(&name), factor * cost(a.variant, a.train.epochs, f))
        })
        .collect();
    ids.extend(g.add("tm", aided, after));
    g.add("tm", vec![Job::new(TM_JOB, &["models/tm.json".into()], 1.0)], &ids);
    TM_JOB.to_owned()
}
