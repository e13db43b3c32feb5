//! What every experiment's stages share: the run directory, cached stage results that are reused
//! when present and *refused* when present but unusable, progress counters, and atomic writes.
//!
//! A cache here is never a silent fallback: a file that exists but does not parse, or a checkpoint
//! that belongs to another layout, is an error naming the file and saying how to redo it. The run
//! directory's `config.toml` (checked by [`crate::run`]) guarantees that every file in it was made
//! under the same config.

use crate::jobs::{Graph, Job as GraphJob, Scope};
use anyhow::{Context, Result};
use causarm_dataset::{Fold, Transitions};
use causarm_models::{
    CvReport, Device, FmConfig, ForwardModel, ImConfig, ImKind, InverseModel, TrainConfig, TrainReport, cpu_threads,
    fold_data, fold_seed, run_jobs,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod job;

pub use job::Job;

/// A run directory `runs/<experiment>/<run name>/` and the places of its parts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run directory at `root` (nothing is created yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The run's name: the directory's own name (`quick-seed0`, or a config file's stem).
    pub fn name(&self) -> &str {
        self.root.file_name().and_then(|n| n.to_str()).unwrap_or("?")
    }

    /// A file or folder directly in the run directory.
    pub fn join(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// `data/`: the Parquet shards of the experiment's routine.
    pub fn data(&self) -> PathBuf {
        self.root.join("data")
    }

    /// `models/`: stage results and checkpoints (created on first use).
    pub fn models(&self) -> Result<PathBuf> {
        self.dir("models")
    }

    /// `models/jobs/`: one file per finished training job, so an interrupted stage resumes job by
    /// job (created on first use).
    pub fn jobs(&self) -> Result<PathBuf> {
        self.dir("models/jobs")
    }

    /// `figures/` (created on first use).
    pub fn figures(&self) -> Result<PathBuf> {
        self.dir("figures")
    }

    fn dir(&self, rel: &str) -> Result<PathBuf> {
        let d = self.root.join(rel);
        std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
        Ok(d)
    }
}

/// The advice every refused cache gives.
fn redo_hint(path: &Path) -> String {
    format!("delete {} to redo that stage (or delete the run directory to redo the run)", path.display())
}

/// A saved stage result: `None` if the file is absent; an error naming the file if it is present
/// but unreadable or not this type (never a silent redo that would overwrite it).
pub fn load_json<T: DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}; {}", path.display(), redo_hint(path))),
    };
    let value = serde_json::from_str(&text).with_context(|| {
        format!(
            "{} holds no usable stage result (damaged, or made by another version); {}",
            path.display(),
            redo_hint(path)
        )
    })?;
    tracing::info!(path = %path.display(), "stage done before; reused");
    Ok(Some(value))
}

/// Writes a stage result as pretty JSON, atomically; returns it.
pub fn save_json<T: Serialize>(path: &Path, value: T) -> Result<T> {
    let text = serde_json::to_string_pretty(&value).context("a stage result serialises")?;
    write_atomic(path, text)?;
    Ok(value)
}

/// A stage result from `path` if it was saved before (refusing an unusable file), else `make`'s,
/// saved there.
pub fn cached_json<T: Serialize + DeserializeOwned>(path: &Path, make: impl FnOnce() -> Result<T>) -> Result<T> {
    match load_json(path)? {
        Some(v) => Ok(v),
        None => save_json(path, make()?),
    }
}

/// A stage result that is the job `id` of the run's graph: loaded from `path` if it was saved
/// before, else made by `make` (when `scope` computes that job; otherwise a missing input) and
/// saved there.
pub fn cached_job<T: Serialize + DeserializeOwned>(
    scope: &Scope,
    id: &str,
    path: &Path,
    make: impl FnOnce() -> Result<T>,
) -> Result<T> {
    if let Some(v) = load_json(path)? {
        scope.compute(id, true)?;
        return Ok(v);
    }
    scope.compute(id, false)?;
    let v = save_json(path, make()?)?;
    scope.finished([id])?;
    Ok(v)
}

/// [`cached_job`] when the walk enters the stage `id` ([`Scope::wants`]), else `None`.
pub fn wanted_job<T: Serialize + DeserializeOwned>(
    scope: &Scope,
    id: &str,
    path: &Path,
    make: impl FnOnce() -> Result<T>,
) -> Result<Option<T>> {
    scope.wants(id).then(|| cached_job(scope, id, path, make)).transpose()
}

/// A model saved before at `path`, loaded by `load` (which checks it against the run's layout):
/// `None` if absent; an error naming the file if present but unusable.
pub fn load_model<M, E>(path: &Path, load: impl FnOnce(&Path) -> Result<M, E>) -> Result<Option<M>>
where
    E: std::error::Error + Send + Sync + 'static,
{
    if !path.exists() {
        return Ok(None);
    }
    let model = load(path).with_context(|| format!("{} cannot be used; {}", path.display(), redo_hint(path)))?;
    tracing::info!(path = %path.display(), "model trained before; reused");
    Ok(Some(model))
}

/// Writes `contents` to `path` atomically (temporary file, fsync, rename, fsync of the directory).
pub fn write_atomic(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    Ok(causarm_layout::atomic::write_atomic(path, contents)?)
}

/// Makes a progress callback for a task of that name, size and unit: the callback takes the number
/// done so far.
pub type Progress<'a> = &'a (dyn Fn(&Task) -> Box<dyn Fn(u64) + Sync> + Sync);

/// A long piece of work, as a progress bar shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Task {
    /// Short name (`datagen`, `FM`, `IMs`).
    pub name: String,
    /// How many units in all.
    pub total: u64,
    /// What one unit is (`episodes`, `epochs`).
    pub unit: &'static str,
}

impl Task {
    /// A task of `total` `unit`s.
    pub fn new(name: &str, total: u64, unit: &'static str) -> Self {
        Task { name: name.into(), total, unit }
    }
}

/// A progress callback for units finished in any order (jobs side by side): each call counts one.
pub fn counter(bar: Box<dyn Fn(u64) + Sync>) -> impl Fn() + Sync {
    let done = std::sync::atomic::AtomicU64::new(0);
    move || bar(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1)
}

/// A progress callback that shows nothing (for tests and library use).
pub fn no_progress(_: &Task) -> Box<dyn Fn(u64) + Sync> {
    Box::new(|_| {})
}

/// What every experiment's model stages read: the run directory, the data, the cross-validation
/// folds, the device and the progress callback. An experiment's own context adds its config.
pub struct StageContext<'a> {
    /// The run directory.
    pub run: &'a RunDir,
    /// Every transition of the run's data.
    pub data: &'a Transitions,
    /// The folds the models are cross-validated on.
    pub folds: &'a [Fold],
    /// Where the models train.
    pub device: &'a Device,
    /// Progress bars.
    pub progress: Progress<'a>,
    /// Which of the run's jobs this process computes ([`Scope::all`] in a local run).
    pub scope: &'a Scope,
}

/// Opens the run's data, splits it 5-fold by episode (seeded by `seed`; the first `folds` folds
/// are used) and runs `f` on the stage context: how every experiment's model stages start.
pub fn with_stage_context<T>(
    run: &RunDir,
    seed: u64,
    folds: usize,
    progress: Progress,
    scope: &Scope,
    f: impl FnOnce(StageContext) -> Result<T>,
) -> Result<T> {
    let device = causarm_models::default_device();
    let data = causarm_dataset::Dataset::open(run.data()).context("opening the experiment's data")?.transitions()?;
    let all = causarm_models::FoldSplit::five_by_episode(seed).folds(&data)?;
    let folds = &all[..folds.min(all.len())];
    f(StageContext { run, data: &data, folds, device: &device, progress, scope })
}

impl std::fmt::Debug for StageContext<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageContext")
            .field("run", self.run)
            .field("transitions", &self.data.len())
            .field("folds", &self.folds.len())
            .finish_non_exhaustive()
    }
}

/// An experiment's stage context: the [`StageContext`] every experiment has (reached through
/// `Deref`) and the experiment's own config.
#[derive(Debug)]
pub struct ExperimentContext<'a, C> {
    /// What every experiment's stages read.
    pub stage: StageContext<'a>,
    /// The experiment's config.
    pub config: &'a C,
}

impl<'a, C> std::ops::Deref for ExperimentContext<'a, C> {
    type Target = StageContext<'a>;
    fn deref(&self) -> &StageContext<'a> {
        &self.stage
    }
}

/// The FM's cross-validation (`models/fm_cv.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FmResults {
    /// Test metrics and training reports per fold.
    pub cv: CvReport,
    /// Training time of the stage's jobs (the folds' and the all-data FM's), summed (s).
    pub wall_s: f64,
}

/// The checkpoint of the FM trained on fold `index`'s training split.
pub fn fold_fm_path(run: &RunDir, index: usize) -> Result<PathBuf> {
    Ok(Job::new(&run.jobs()?, &format!("fm-fold{index}")).checkpoint)
}

/// The job id of the FM of fold `index`.
pub fn fm_fold_job(index: usize) -> String {
    format!("fm/fold{index}")
}

/// The job id of the FM trained on all data.
pub const FM_ALL_JOB: &str = "fm/all";

/// The job id of the FM stage's cross-validation record (`models/fm_cv.json`).
pub const FM_JOB: &str = "fm";

/// The FM stage's jobs for the run's graph, each after the jobs `after`: one per fold and the
/// all-data FM, then the record of the folds ([`FM_JOB`]) after those.
pub fn fm_graph(g: &mut Graph, folds: usize, cost_s: f64, after: &[String]) {
    let jobs = (0..folds)
        .map(|i| {
            let files = [format!("models/jobs/fm-fold{i}.ckpt"), format!("models/jobs/fm-fold{i}.json")];
            GraphJob::new(fm_fold_job(i), &files, cost_s)
        })
        .chain([GraphJob::new(
            FM_ALL_JOB,
            &["models/fm.ckpt".into(), "models/fm.safetensors".into(), "models/fm.json".into()],
            cost_s,
        )])
        .collect();
    let ids = g.add("fm", jobs, after);
    g.add("fm", vec![GraphJob::new(FM_JOB, &["models/fm_cv.json".into()], 0.0)], &ids);
}

/// The IM stage's jobs for the run's graph ([`im_graph_jobs`] of [`IM_JOB`], after `after`),
/// then its record (`models/im_cv.json`) after them.
pub fn im_graph(g: &mut Graph, folds: usize, names: &[&str], cost_s: impl Fn(usize) -> f64, after: &[String]) {
    let ids = g.add("im", im_graph_jobs(IM_JOB, folds, names, cost_s), after);
    g.add("im", vec![GraphJob::new(IM_JOB, &["models/im_cv.json".into()], 1.0)], &ids);
}

/// The FM over the folds (test metrics, `models/fm_cv.json`; each fold's model is kept as
/// [`fold_fm_path`] with its record) and the FM trained on all data (`models/fm.ckpt`,
/// `models/fm.safetensors`, its training report `models/fm.json`), side by side, each reused
/// when saved before.
pub fn fm_stage(cx: &StageContext, fm_config: &FmConfig, fm_train: &TrainConfig) -> Result<(ForwardModel, FmResults)> {
    let models = cx.run.models()?;
    let jobs_dir = cx.run.jobs()?;
    let cv_path = models.join("fm_cv.json");
    let all = Job::new(&models, "fm");
    let cached_cv = cv_path.exists();
    let fold_job = |i: usize| Job::new(&jobs_dir, &format!("fm-fold{i}"));
    let n = cx.folds.len();
    let ids: Vec<String> = cx.folds.iter().map(|f| fm_fold_job(f.index)).chain([FM_ALL_JOB.to_owned()]).collect();
    let done: Vec<bool> =
        cx.folds.iter().map(|f| cached_cv || fold_job(f.index).is_done()).chain([all.is_done()]).collect();
    let todo = cx.scope.select(&ids, &done)?;
    let epochs = fm_train.epochs;
    let tick = counter((cx.progress)(&Task::new("FM", (todo.len() * epochs) as u64, "epochs")));
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        let on_epoch = |_: usize, _: f64| tick();
        if let Some(fold) = cx.folds.get(todo[k]) {
            let (tr, te) = fold_data(cx.data, fold)?;
            let train = TrainConfig { seed: fold_seed(fm_train.seed, fold.index), ..fm_train.clone() };
            let (fm, report) = ForwardModel::train(&tr, fm_config, &train, cx.device, &on_epoch)?;
            fold_job(fold.index).finish(|p| Ok(fm.save(p)?), (fm.evaluate(&te)?, report))?;
        } else {
            let (fm, report) = ForwardModel::train(cx.data, fm_config, fm_train, cx.device, &on_epoch)?;
            let save = |p: &Path| -> Result<()> {
                fm.save(p)?;
                Ok(fm.export_safetensors(all.beside("safetensors"))?)
            };
            all.finish(save, report)?;
        }
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    let (fm, _): (ForwardModel, TrainReport) = all.load(|p| ForwardModel::load_for(p, &cx.data.layout, cx.device))?;
    let fm_record = all.record.clone();
    let cv = cached_job(cx.scope, FM_JOB, &cv_path, || {
        let mut wall_s = load_json::<TrainReport>(&fm_record)?.map_or(0.0, |r| r.wall_s);
        let (mut metrics, mut reports) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for fold in cx.folds {
            let record = fold_job(fold.index).record;
            let (m, r): (causarm_models::Metrics, TrainReport) = load_json(&record)?.with_context(|| {
                format!("{} is missing: the job {} has not run", record.display(), fm_fold_job(fold.index))
            })?;
            wall_s += r.wall_s;
            metrics.push(m);
            reports.push(r);
        }
        Ok(FmResults { cv: CvReport::new(metrics, reports), wall_s })
    })?;
    Ok((fm, cv))
}

/// One inverse model trained on every fold: its name (in the jobs' file names), kind,
/// architecture and training.
#[derive(Debug, Clone, Copy)]
pub struct ImVariant<'a> {
    /// Names the jobs' files: `models/jobs/im-<name>-fold<i>.ckpt` and `.json`.
    pub name: &'a str,
    /// Which inverse network.
    pub kind: ImKind,
    /// Its architecture.
    pub config: &'a ImConfig,
    /// Its training.
    pub train: &'a TrainConfig,
}

/// The job id of variant `name`'s IM of fold `index`, among the jobs of `stage`.
pub fn im_fold_job(stage: &str, name: &str, index: usize) -> String {
    format!("{stage}/{name}/fold{index}")
}

/// The jobs of [`im_fold_jobs`] for the run's graph (fold-major), each costing `cost_s(variant)`.
pub fn im_graph_jobs(stage: &str, folds: usize, names: &[&str], cost_s: impl Fn(usize) -> f64) -> Vec<GraphJob> {
    (0..folds)
        .flat_map(|i| names.iter().enumerate().map(move |(v, name)| (i, v, name)))
        .map(|(i, v, name)| {
            let stem = format!("models/jobs/im-{name}-fold{i}");
            GraphJob::new(im_fold_job(stage, name, i), &[format!("{stem}.ckpt"), format!("{stem}.json")], cost_s(v))
        })
        .collect()
}

/// Trains every variant on every fold's training split, side by side (one job per fold and
/// variant, [`im_fold_job`] of `stage`, each saved under `models/jobs/` and reused on a rerun):
/// the models and their training reports, fold-major (`[fold 0: variants..., fold 1: ...]`).
pub fn im_fold_jobs(
    cx: &StageContext,
    stage: &str,
    variants: &[ImVariant],
) -> Result<Vec<(InverseModel, TrainReport)>> {
    let n = variants.len();
    let jobs_dir = cx.run.jobs()?;
    let pairs: Vec<(&Fold, &ImVariant)> = cx.folds.iter().flat_map(|f| variants.iter().map(move |v| (f, v))).collect();
    let job = |(fold, v): (&Fold, &ImVariant)| Job::new(&jobs_dir, &format!("im-{}-fold{}", v.name, fold.index));
    let ids: Vec<String> = pairs.iter().map(|(f, v)| im_fold_job(stage, v.name, f.index)).collect();
    if !cx.scope.wants_any(&ids) {
        // One job of the run, which needs none of these.
        return Ok(Vec::new());
    }
    let done: Vec<bool> = pairs.iter().map(|&p| job(p).is_done()).collect();
    let todo = cx.scope.select(&ids, &done)?;
    let total: usize = todo.iter().map(|&j| pairs[j].1.train.epochs).sum();
    let tick = counter((cx.progress)(&Task::new("IMs", total as u64, "epochs")));
    run_jobs(todo.len(), cpu_threads(), |k| -> Result<()> {
        let (fold, v) = pairs[todo[k]];
        let (tr, _) = fold_data(cx.data, fold)?;
        let train = TrainConfig { seed: fold_seed(v.train.seed, fold.index), ..v.train.clone() };
        let (im, report) = InverseModel::train(v.kind, &tr, v.config, &train, cx.device, &|_, _| tick())?;
        job((fold, v)).finish(|p| Ok(im.save(p)?), report)?;
        Ok(())
    })?;
    cx.scope.finished(todo.iter().map(|&j| ids[j].as_str()))?;
    debug_assert_eq!(pairs.len(), cx.folds.len() * n);
    pairs.iter().map(|&p| job(p).load(|q| InverseModel::load_for(q, &cx.data.layout, cx.device))).collect()
}

/// The job id of the IM stage (`models/im_cv.json`), which holds the IMs of the folds.
pub const IM_JOB: &str = "im";

/// One inverse model's cross-validation (`models/im_cv.json` in experiments 2 and 3).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImResults {
    /// Test metrics and training reports per fold.
    pub cv: CvReport,
    /// Training time of the folds' IMs, summed (s).
    pub wall_s: f64,
}

/// One inverse model over the folds ([`im_fold_jobs`]), each fold's model evaluated on its held-out
/// split; every head in `heads` must be among its outputs (a layout without one is another
/// experiment's).
pub fn im_cv(cx: &StageContext, variant: ImVariant, heads: &[&str]) -> Result<ImResults> {
    let trained = im_fold_jobs(cx, IM_JOB, &[variant])?;
    let wall_s = trained.iter().map(|(_, r)| r.wall_s).sum();
    let mut metrics = Vec::new();
    let mut reports = Vec::new();
    for (fold, (im, report)) in cx.folds.iter().zip(trained) {
        let (_, te) = fold_data(cx.data, fold)?;
        metrics.push(im.evaluate(&te)?);
        reports.push(report);
    }
    let cv = CvReport::new(metrics, reports);
    for head in heads {
        cv.group(head).with_context(|| format!("the IM has no `{head}` head"))?;
    }
    Ok(ImResults { cv, wall_s })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new().prefix(&format!("causarm-pipeline-{name}-")).tempdir().unwrap()
    }

    #[test]
    fn a_cached_result_is_reused_and_a_damaged_one_refused_by_name() {
        let d = dir("cache");
        let p = d.path().join("stage.json");
        assert_eq!(cached_json(&p, || Ok(vec![1.5f64, 2.0])).unwrap(), vec![1.5, 2.0]);
        let again: Vec<f64> = cached_json(&p, || panic!("must not be redone")).unwrap();
        assert_eq!(again, vec![1.5, 2.0]);
        std::fs::write(&p, "{ half").unwrap();
        let err = format!("{:#}", cached_json(&p, || Ok(vec![0.0f64])).unwrap_err());
        assert!(err.contains("stage.json") && err.contains("delete"), "{err}");
        // Refused, not overwritten.
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{ half");
    }

    #[test]
    fn an_unusable_model_is_an_error_naming_it() {
        let d = dir("model");
        let p = d.path().join("fm.ckpt");
        let none: Option<u8> = load_model(&p, |_| Ok::<u8, std::io::Error>(1)).unwrap();
        assert!(none.is_none());
        std::fs::write(&p, "x").unwrap();
        let err = load_model(&p, |_| Err::<u8, _>(std::io::Error::other("another layout"))).unwrap_err();
        let err = format!("{err:#}");
        assert!(err.contains("fm.ckpt") && err.contains("another layout"), "{err}");
    }
}
