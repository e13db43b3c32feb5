//! A run as a graph of jobs: what `causarm jobs` writes and `causarm job` runs one at a time, so
//! that a scheduler outside the process (the Ray driver in `python/`) can spread a run over a
//! cluster.
//!
//! There is one pipeline. Each experiment's stages are walked in one order, and every place that
//! saves a result (a training job's checkpoint and record, a stage's JSON) is a *point* named by a
//! job id. A local run walks with [`Scope::all`] and computes every point not yet saved; `causarm
//! job DIR ID` walks with [`Scope::only`]: it loads every point saved before, computes the one
//! named `ID` (or the points inside it: `tm` holds `tm/v1`, ...) and stops there with [`Done`].
//! A point it reaches unsaved that is neither is a missing input, an error naming the job that
//! makes it. So a job computes exactly what the local run computes at that point, from the same
//! saved inputs, and the bytes are the same.
//!
//! The graph ([`Graph`]) lists the jobs in layers, in the walk's order: the jobs of one layer are
//! siblings of one stage (folds, variants, shards) and wait for every job of the layers before.

use anyhow::{Result, bail, ensure};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};

/// The job that writes the run's report (`metrics.json`, `report.md`, figures): the graph's last.
pub const REPORT: &str = "report";

/// The job that lists the data's shards in the manifest, after every `data/shard-N` job.
pub const DATA_MERGE: &str = "data/merge";

/// The id of data generation's shard job `i`.
pub fn shard_job(i: u64) -> String {
    format!("data/shard-{i}")
}

/// Which points of the walk this process computes.
#[derive(Debug, Default)]
pub struct Scope {
    only: Option<String>,
    /// The jobs the target waits for, directly or not: the stages the walk must load.
    needs: BTreeSet<String>,
    /// Whether the walk has passed the target already done (a rerun of a finished job).
    passed: AtomicBool,
}

/// The walk reached the end of its one job (computed, or found done before): not a failure.
#[derive(Debug)]
pub struct Done(pub String);

impl std::fmt::Display for Done {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "job {} is done", self.0)
    }
}

impl std::error::Error for Done {}

impl Scope {
    /// Every point not yet saved (a local run).
    pub fn all() -> Self {
        Scope::default()
    }

    /// The point `id` (and the points inside it) only, from the saved results of the jobs it
    /// `needs` ([`Graph::needs`]); the walk skips every other stage ([`Scope::wants`]).
    pub fn only(id: &str, needs: BTreeSet<String>) -> Self {
        Scope { only: Some(id.to_owned()), needs, passed: AtomicBool::new(false) }
    }

    /// Whether the walk enters the stage whose job is `id`: always in a local run; for one job,
    /// when the stage holds it or is one it needs.
    pub fn wants(&self, id: &str) -> bool {
        match &self.only {
            None => true,
            Some(target) => Self::holds(id, target) || self.needs.contains(id),
        }
    }

    /// Whether the walk enters a stage of sibling jobs `ids` (one of them [`Scope::wants`]).
    pub fn wants_any(&self, ids: &[String]) -> bool {
        ids.iter().any(|id| self.wants(id))
    }

    /// The job this scope runs alone, if any.
    pub fn target(&self) -> Option<&str> {
        self.only.as_deref()
    }

    /// Whether the point `point` is the target or holds it (`tm` holds `tm/v1`).
    fn holds(point: &str, target: &str) -> bool {
        target == point || target.strip_prefix(point).is_some_and(|rest| rest.starts_with('/'))
    }

    /// At the point `id`, saved before (`done`) or not: whether to compute it now. An unsaved
    /// point outside the target is a missing input; once the target was found saved, the next
    /// unsaved point ends the walk ([`Done`]).
    pub fn compute(&self, id: &str, done: bool) -> Result<bool> {
        let Some(target) = &self.only else { return Ok(!done) };
        if done {
            if Self::holds(id, target) {
                self.passed.store(true, Ordering::Relaxed);
            }
            return Ok(false);
        }
        if self.passed.load(Ordering::Relaxed) {
            return Err(Done(target.clone()).into());
        }
        if Self::holds(id, target) {
            return Ok(true);
        }
        bail!(missing(target, id))
    }

    /// Among sibling points `ids` (saved: `done`), the indices to compute now: every unsaved one
    /// in a local run; the target alone when it is one of them.
    pub fn select(&self, ids: &[String], done: &[bool]) -> Result<Vec<usize>> {
        assert_eq!(ids.len(), done.len(), "one flag per sibling");
        let pending: Vec<usize> = (0..ids.len()).filter(|&i| !done[i]).collect();
        let Some(target) = &self.only else { return Ok(pending) };
        if let Some(i) = ids.iter().position(|id| Self::holds(id, target)) {
            if !done[i] {
                return Ok(vec![i]);
            }
            self.passed.store(true, Ordering::Relaxed);
        }
        match pending.first() {
            None => Ok(Vec::new()),
            Some(_) if self.passed.load(Ordering::Relaxed) => Err(Done(target.clone()).into()),
            Some(&i) => bail!(missing(target, &ids[i])),
        }
    }

    /// After the points `ids` were computed and saved: ends the walk if one was the target.
    pub fn finished<'a>(&self, ids: impl IntoIterator<Item = &'a str>) -> Result<()> {
        match &self.only {
            Some(target) if ids.into_iter().any(|id| id == target) => Err(Done(target.clone()).into()),
            _ => Ok(()),
        }
    }
}

fn missing(target: &str, id: &str) -> String {
    format!("job {target} needs job {id}, which has not run yet: run `causarm job DIR {id}` first")
}

/// The result of a stage the walk entered: an error when it skipped it, which means the graph
/// does not list that stage among the inputs of the job being run (a bug of the graph).
pub fn entered<T>(stage: Option<T>, id: &str) -> Result<T> {
    stage.ok_or_else(|| anyhow::anyhow!("stage {id} was skipped, but this job reads it: the run's graph must list it"))
}

/// Whether an error is the walk's normal end ([`Done`]).
pub fn is_done(e: &anyhow::Error) -> bool {
    e.downcast_ref::<Done>().is_some()
}

/// One job of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobSpec {
    /// Unique in the run (`fm/fold0`, `tm/v1`, `report`): `causarm job DIR ID` runs it.
    pub id: String,
    /// The stage it belongs to (`datagen`, `fm`, `im`, ...).
    pub stage: String,
    /// Files it reads, relative to the run directory (`data/` for the merged data set).
    pub reads: Vec<String>,
    /// Files it writes, relative to the run directory; it is done when they exist.
    pub writes: Vec<String>,
    /// Jobs it waits for.
    pub after: Vec<String>,
    /// Threads it runs on (the CPUs a scheduler should give it).
    pub threads: usize,
    /// Its estimated cost in core-seconds ([`Cost`]).
    pub cost_s: f64,
}

/// A job before it is placed in the graph: what it is and what it writes.
#[derive(Debug, Clone)]
pub struct Job {
    /// Its id.
    pub id: String,
    /// Files it writes.
    pub writes: Vec<String>,
    /// Its estimated cost in core-seconds.
    pub cost_s: f64,
    /// The threads it runs on (1 unless [`Job::threads`] says more).
    pub threads: usize,
}

impl Job {
    /// A job `id` writing `writes`, costing `cost_s` core-seconds, on one thread.
    pub fn new(id: impl Into<String>, writes: &[String], cost_s: f64) -> Self {
        Job { id: id.into(), writes: writes.to_vec(), cost_s, threads: 1 }
    }

    /// The same job on `threads` threads.
    pub fn threads(self, threads: usize) -> Self {
        Job { threads: threads.max(1), ..self }
    }
}

/// The jobs of one run, in layers (see the module's documentation), as `causarm jobs` writes
/// them to `jobs.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Graph {
    /// The experiment (written as its number).
    pub experiment: crate::Experiment,
    /// Every job, each after the jobs it waits for.
    pub jobs: Vec<JobSpec>,
    /// The ids of the last [`Graph::layer`].
    #[serde(skip)]
    last: Vec<String>,
}

impl Graph {
    /// An empty graph of `experiment`.
    pub fn new(experiment: crate::Experiment) -> Self {
        Graph { experiment, jobs: Vec::new(), last: Vec::new() }
    }

    /// Adds jobs of stage `stage` that wait for the jobs `after`; returns their ids.
    pub fn add(&mut self, stage: &str, jobs: Vec<Job>, after: &[String]) -> Vec<String> {
        let mut reads = vec!["config.toml".to_owned()];
        if stage != "datagen" {
            reads.push("data/manifest.json".to_owned());
        }
        reads.extend(self.jobs.iter().filter(|j| after.contains(&j.id)).flat_map(|j| j.writes.iter().cloned()));
        let ids: Vec<String> = jobs.iter().map(|j| j.id.clone()).collect();
        for j in jobs {
            let spec = JobSpec {
                id: j.id,
                stage: stage.to_owned(),
                reads: reads.clone(),
                writes: j.writes,
                after: after.to_vec(),
                threads: j.threads,
                cost_s: j.cost_s,
            };
            self.jobs.push(spec);
        }
        ids
    }

    /// Adds jobs of stage `stage` that wait for the jobs of the last [`Graph::layer`] (none when
    /// `jobs` is empty: an optional stage); returns their ids.
    pub fn layer(&mut self, stage: &str, jobs: Vec<Job>) -> Vec<String> {
        if jobs.is_empty() {
            return Vec::new();
        }
        let after = std::mem::take(&mut self.last);
        self.last = self.add(stage, jobs, &after);
        self.last.clone()
    }

    /// The ids of the jobs whose id starts with `prefix`.
    pub fn ids(&self, prefix: &str) -> Vec<String> {
        self.jobs.iter().filter(|j| j.id.starts_with(prefix)).map(|j| j.id.clone()).collect()
    }

    /// Every job `id` waits for, directly or not.
    pub fn needs(&self, id: &str) -> std::collections::BTreeSet<String> {
        let mut out = std::collections::BTreeSet::new();
        let mut stack = vec![id.to_owned()];
        while let Some(j) = stack.pop() {
            if let Some(spec) = self.jobs.iter().find(|s| s.id == j) {
                for a in &spec.after {
                    if out.insert(a.clone()) {
                        stack.push(a.clone());
                    }
                }
            }
        }
        out
    }

    /// Adds the last layer: jobs that wait for every job no other job waits for.
    pub fn last(&mut self, stage: &str, jobs: Vec<Job>) {
        let waited: std::collections::HashSet<&str> =
            self.jobs.iter().flat_map(|j| j.after.iter().map(String::as_str)).collect();
        let sinks: Vec<String> =
            self.jobs.iter().filter(|j| !waited.contains(j.id.as_str())).map(|j| j.id.clone()).collect();
        self.last = self.add(stage, jobs, &sinks);
    }

    /// The job `id`, or an error listing how to see them all.
    pub fn job(&self, id: &str) -> Result<&JobSpec> {
        match self.jobs.iter().find(|j| j.id == id) {
            Some(j) => Ok(j),
            None => bail!(
                "there is no job `{id}` in this run's graph of {} jobs; `causarm jobs` writes them all to jobs.json",
                self.jobs.len()
            ),
        }
    }

    /// The job that writes the file `rel` (relative to the run directory; a write ending in `/`
    /// is a folder the job writes into).
    pub fn writer_of(&self, rel: &str) -> Option<&JobSpec> {
        self.jobs
            .iter()
            .find(|j| j.writes.iter().any(|w| w == rel || (w.ends_with('/') && rel.starts_with(w.as_str()))))
    }

    /// What in the finished run directory `dir` disagrees with the graph: a file that no job
    /// declares (beside `config.toml` and `jobs.json`), a declared file that is missing. Empty
    /// when the graph tells a scheduler the truth about the run.
    pub fn audit(&self, dir: &std::path::Path) -> Vec<String> {
        let mut found = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                } else if let Ok(rel) = path.strip_prefix(dir) {
                    found.push(rel.to_string_lossy().replace('\\', "/"));
                }
            }
        }
        found.sort();
        let mut out: Vec<String> = found
            .iter()
            .filter(|f| !matches!(f.as_str(), "config.toml" | "jobs.json") && self.writer_of(f).is_none())
            .map(|f| format!("{f}: written, but no job declares it"))
            .collect();
        for j in &self.jobs {
            for w in &j.writes {
                if !dir.join(w).exists() {
                    out.push(format!("{w}: declared by job {}, but missing", j.id));
                }
            }
        }
        out
    }

    /// Checks that ids are unique and that every job waits only for jobs listed before it.
    pub fn validate(&self) -> Result<()> {
        let mut seen = std::collections::HashSet::new();
        for j in &self.jobs {
            for a in &j.after {
                ensure!(seen.contains(a.as_str()), "job {} waits for {a}, which is not before it", j.id);
            }
            ensure!(seen.insert(j.id.as_str()), "job id {} appears twice", j.id);
        }
        Ok(())
    }

    /// The sum of every job's cost (core-seconds).
    pub fn total_cost_s(&self) -> f64 {
        self.jobs.iter().map(|j| j.cost_s).sum()
    }

    /// The longest chain of waiting jobs (seconds): no number of nodes makes the run shorter.
    pub fn critical_path_s(&self) -> f64 {
        let mut finish = std::collections::HashMap::new();
        for j in &self.jobs {
            let start = j.after.iter().map(|a| finish[a.as_str()]).fold(0.0, f64::max);
            finish.insert(j.id.as_str(), start + j.cost_s);
        }
        finish.values().copied().fold(0.0, f64::max)
    }

    /// The run's estimated wall time (seconds) on `nodes` nodes of `cores` cores each: the jobs
    /// placed in order, each on the core that is free first once the jobs it waits for are done
    /// (list scheduling).
    pub fn estimate_s(&self, nodes: usize, cores: usize) -> f64 {
        let mut free = vec![0.0f64; (nodes * cores).max(1)];
        let mut finish = std::collections::HashMap::new();
        for j in &self.jobs {
            let ready = j.after.iter().map(|a| finish[a.as_str()]).fold(0.0, f64::max);
            let (k, at) = free.iter().copied().enumerate().min_by(|a, b| a.1.total_cmp(&b.1)).expect("one core");
            let end = ready.max(at) + j.cost_s;
            free[k] = end;
            finish.insert(j.id.as_str(), end);
        }
        finish.values().copied().fold(0.0, f64::max)
    }
}

/// The cost model behind [`JobSpec::cost_s`]: core-seconds per unit of work on the project's
/// reference machine (2 cores, AVX2 and FMA, no AVX-512), fitted to the job records of a quick
/// run there (`docs/scale-out.md` says how). Only the ratios between jobs and the order of
/// magnitude matter to a scheduler; a job's own record says what it took.
#[derive(Debug, Clone, Copy)]
pub struct Cost {
    /// One simulated environment step of data generation or of an executed plan.
    pub sim_step_s: f64,
    /// One multiply-add of training a dense network (forward and backward counted).
    pub train_madd_s: f64,
    /// What one row of one epoch costs beside its multiply-adds (batching, optimiser, heads).
    pub train_row_s: f64,
    /// How many times slower a multiply-add of the recurrent cells trains than a dense one.
    pub recurrent_factor: f64,
}

impl Cost {
    /// The reference machine's rates.
    pub const REFERENCE: Cost =
        Cost { sim_step_s: 1.5e-4, train_madd_s: 1.0e-10, train_row_s: 1.0e-5, recurrent_factor: 3.0 };

    /// Training `epochs` epochs over `rows` rows of a network of `params` weights: about three
    /// multiply-adds per weight per row (forward, and twice backward), and a fixed cost per row.
    pub fn train(self, epochs: usize, rows: usize, params: usize) -> f64 {
        epochs as f64 * rows as f64 * (3.0 * params as f64 * self.train_madd_s + self.train_row_s)
    }

    /// Simulating `steps` environment steps.
    pub fn sim(self, steps: u64) -> f64 {
        steps as f64 * self.sim_step_s
    }
}

/// The weights of a dense chain `inputs -> hidden... -> outputs` (biases left out).
pub fn dense_params(inputs: usize, hidden: &[usize], outputs: usize) -> usize {
    let widths: Vec<usize> = std::iter::once(inputs).chain(hidden.iter().copied()).chain([outputs]).collect();
    widths.windows(2).map(|w| w[0] * w[1]).sum()
}

/// The weights of a multi-head FM: a trunk on `inputs`, then `heads` heads sharing `outputs`.
pub fn fm_params(trunk: &[usize], head: &[usize], inputs: usize, outputs: usize, heads: usize) -> usize {
    let last = trunk.last().copied().unwrap_or(inputs);
    let trunk_params = dense_params(inputs, &trunk[..trunk.len().saturating_sub(1)], last);
    trunk_params + heads * dense_params(last, head, outputs.div_ceil(heads.max(1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_local_scope_computes_every_unsaved_point() {
        let s = Scope::all();
        assert!(s.compute("fm", false).unwrap());
        assert!(!s.compute("fm", true).unwrap());
        assert_eq!(s.select(&ids(&["a", "b", "c"]), &[false, true, false]).unwrap(), vec![0, 2]);
        s.finished(["a", "c"]).unwrap();
    }

    #[test]
    fn one_job_computes_its_point_alone_and_refuses_a_missing_input() {
        let s = Scope::only("tm/v5", BTreeSet::new());
        assert!(!s.compute("fm", true).unwrap());
        let e = s.compute("im", false).unwrap_err().to_string();
        assert!(e.contains("needs job im") && e.contains("causarm job DIR im"), "{e}");
        assert!(s.compute("tm", false).unwrap(), "tm holds tm/v5");
        assert!(!Scope::holds("tm", "tmx/v5") && Scope::holds("tm", "tm/v5/a"));
        assert_eq!(s.select(&ids(&["tm/v1", "tm/v5"]), &[false, false]).unwrap(), vec![1]);
        assert!(s.finished(["tm/v1"]).is_ok());
        assert!(is_done(&s.finished(["tm/v5"]).unwrap_err()));
        // Siblings of a target elsewhere must all be saved.
        let e = Scope::only("plans", BTreeSet::new()).select(&ids(&["tm/v1", "tm/v5"]), &[true, false]).unwrap_err();
        assert!(e.to_string().contains("needs job tm/v5"), "{e}");
    }

    #[test]
    fn a_finished_job_run_again_ends_at_the_next_unsaved_point() {
        let s = Scope::only("fm/fold1", BTreeSet::new());
        assert!(is_done(&s.select(&ids(&["fm/fold0", "fm/fold1"]), &[false, true]).unwrap_err()));
        let s = Scope::only("fm/fold1", BTreeSet::new());
        assert!(s.select(&ids(&["fm/fold0", "fm/fold1"]), &[true, true]).unwrap().is_empty());
        assert!(is_done(&s.compute("fm", false).unwrap_err()), "a rerun is a no-op");
    }

    #[test]
    fn layers_wait_for_the_layer_before_and_estimates_follow_the_costs() {
        let mut g = Graph::new(crate::Experiment::Two);
        let w = |f: &str| vec![f.to_owned()];
        g.layer("datagen", vec![Job::new("d0", &w("a"), 4.0), Job::new("d1", &w("b"), 2.0)]);
        g.layer("datagen", vec![Job::new("merge", &w("m"), 1.0)]);
        g.layer("fm", Vec::new());
        g.layer("fm", vec![Job::new("f0", &w("c"), 3.0), Job::new("f1", &w("d"), 3.0)]);
        g.validate().unwrap();
        let f1 = g.job("f1").unwrap();
        assert_eq!(f1.after, ["merge"]);
        assert!(f1.reads.contains(&"m".to_owned()) && f1.reads.contains(&"data/manifest.json".to_owned()));
        assert_eq!(g.job("merge").unwrap().after, ["d0", "d1"]);
        assert!(g.job("x").unwrap_err().to_string().contains("no job `x`"));
        assert_eq!(g.total_cost_s(), 13.0);
        assert_eq!(g.critical_path_s(), 8.0);
        assert_eq!(g.estimate_s(1, 1), 13.0);
        assert_eq!(g.estimate_s(1, 2), 8.0);
        assert_eq!(g.estimate_s(8, 2), 8.0);
        g.add("side", vec![Job::new("s", &w("s"), 1.0)], &[]);
        g.last("report", vec![Job::new("r", &w("r"), 1.0)]);
        assert_eq!(g.job("r").unwrap().after, ["f0", "f1", "s"]);
        let needs = g.needs("r");
        assert_eq!(needs.len(), 6, "{needs:?}");
        let s = Scope::only("f0", g.needs("f0"));
        assert!(s.wants("merge") && s.wants("f0") && !s.wants("f1") && !s.wants("s"));
        assert!(s.wants_any(&["f1".into(), "d0".into()]) && Scope::all().wants("anything"));
    }
}
