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

    /// The point `id` (and the points inside it) only.
    pub fn only(id: &str) -> Self {
        Scope { only: Some(id.to_owned()), passed: AtomicBool::new(false) }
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
}

impl Job {
    /// A job `id` writing `writes`, costing `cost_s` core-seconds.
    pub fn new(id: impl Into<String>, writes: &[String], cost_s: f64) -> Self {
        Job { id: id.into(), writes: writes.to_vec(), cost_s }
    }
}

/// The jobs of one run, in layers (see the module's documentation), as `causarm jobs` writes
/// them to `jobs.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Graph {
    /// The experiment (1, 2 or 3).
    pub experiment: u8,
    /// Every job, each after the jobs it waits for.
    pub jobs: Vec<JobSpec>,
}

impl Graph {
    /// An empty graph of experiment `n`.
    pub fn new(experiment: u8) -> Self {
        Graph { experiment, jobs: Vec::new() }
    }

    /// Adds a layer of sibling jobs of stage `stage`, each waiting for the whole layer before
    /// (none when empty: an optional stage).
    pub fn layer(&mut self, stage: &str, jobs: Vec<Job>) {
        if jobs.is_empty() {
            return;
        }
        let before = self.last_layer();
        let reads: Vec<String> = {
            let mut r = vec!["config.toml".to_owned()];
            if stage != "datagen" {
                r.push("data/manifest.json".to_owned());
            }
            r.extend(self.jobs.iter().filter(|j| before.contains(&j.id)).flat_map(|j| j.writes.iter().cloned()));
            r
        };
        let layer_id = self.jobs.last().map_or(0, |j| layer_of(j) + 1);
        for j in jobs {
            self.jobs.push(JobSpec {
                id: j.id,
                stage: format!("{stage}#{layer_id}"),
                reads: reads.clone(),
                writes: j.writes,
                after: before.clone(),
                threads: 1,
                cost_s: j.cost_s,
            });
        }
    }

    /// Adds a job that waits for nothing (work only the last layer needs), first in the list.
    pub fn side(&mut self, stage: &str, job: Job) {
        let spec = JobSpec {
            id: job.id,
            stage: format!("{stage}#side"),
            reads: vec!["config.toml".to_owned()],
            writes: job.writes,
            after: Vec::new(),
            threads: 1,
            cost_s: job.cost_s,
        };
        self.jobs.insert(0, spec);
    }

    /// Adds the last layer: jobs that wait for every job no other job waits for.
    pub fn last(&mut self, stage: &str, jobs: Vec<Job>) {
        let waited: std::collections::HashSet<&str> =
            self.jobs.iter().flat_map(|j| j.after.iter().map(String::as_str)).collect();
        let sinks: Vec<String> =
            self.jobs.iter().filter(|j| !waited.contains(j.id.as_str())).map(|j| j.id.clone()).collect();
        let before = self.jobs.len();
        self.layer(stage, jobs);
        let reads: Vec<String> = std::iter::once("config.toml".to_owned())
            .chain(self.jobs.iter().filter(|j| sinks.contains(&j.id)).flat_map(|j| j.writes.iter().cloned()))
            .collect();
        for j in &mut self.jobs[before..] {
            j.after = sinks.clone();
            j.reads = reads.clone();
        }
    }

    /// The ids of the last layer.
    fn last_layer(&self) -> Vec<String> {
        let Some(last) = self.jobs.last() else { return Vec::new() };
        self.jobs.iter().filter(|j| j.stage == last.stage).map(|j| j.id.clone()).collect()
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

fn layer_of(j: &JobSpec) -> usize {
    j.stage.rsplit_once('#').and_then(|(_, n)| n.parse().ok()).unwrap_or(0)
}

/// The cost model behind [`JobSpec::cost_s`]: core-seconds per unit of work, measured on this
/// project's reference machine (2 cores, AVX2) by `docs/scale-out.md`'s command. Only ratios
/// between jobs and the order of magnitude matter to a scheduler.
#[derive(Debug, Clone, Copy)]
pub struct Cost {
    /// One simulated environment step of data generation.
    pub sim_step_s: f64,
    /// One multiply-add of training (forward and backward counted).
    pub train_madd_s: f64,
}

impl Cost {
    /// The reference machine's rates.
    pub const REFERENCE: Cost = Cost { sim_step_s: 2.0e-4, train_madd_s: 1.0e-9 };

    /// Training `epochs` epochs over `rows` rows of a network of `params` weights (about three
    /// multiply-adds per weight per row: forward, and twice backward).
    pub fn train(self, epochs: usize, rows: usize, params: usize) -> f64 {
        3.0 * epochs as f64 * rows as f64 * params as f64 * self.train_madd_s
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
        let s = Scope::only("tm/v5");
        assert!(!s.compute("fm", true).unwrap());
        let e = s.compute("im", false).unwrap_err().to_string();
        assert!(e.contains("needs job im") && e.contains("causarm job DIR im"), "{e}");
        assert!(s.compute("tm", false).unwrap(), "tm holds tm/v5");
        assert!(!Scope::holds("tm", "tmx/v5") && Scope::holds("tm", "tm/v5/a"));
        assert_eq!(s.select(&ids(&["tm/v1", "tm/v5"]), &[false, false]).unwrap(), vec![1]);
        assert!(s.finished(["tm/v1"]).is_ok());
        assert!(is_done(&s.finished(["tm/v5"]).unwrap_err()));
        // Siblings of a target elsewhere must all be saved.
        let e = Scope::only("plans").select(&ids(&["tm/v1", "tm/v5"]), &[true, false]).unwrap_err();
        assert!(e.to_string().contains("needs job tm/v5"), "{e}");
    }

    #[test]
    fn a_finished_job_run_again_ends_at_the_next_unsaved_point() {
        let s = Scope::only("fm/fold1");
        assert_eq!(
            s.select(&ids(&["fm/fold0", "fm/fold1"]), &[false, true]).map_err(|e| is_done(&e)).unwrap_err(),
            true
        );
        let s = Scope::only("fm/fold1");
        assert!(s.select(&ids(&["fm/fold0", "fm/fold1"]), &[true, true]).unwrap().is_empty());
        assert!(is_done(&s.compute("fm", false).unwrap_err()), "a rerun is a no-op");
    }

    #[test]
    fn layers_wait_for_the_layer_before_and_estimates_follow_the_costs() {
        let mut g = Graph::new(2);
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
    }
}
