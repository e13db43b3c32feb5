//! A run as a graph of jobs (`causarm jobs`, `causarm job`): run one job at a time, a run has the
//! bytes of a local run; each job writes exactly the files it declares, and a finished one run
//! again does nothing; an unknown job, a missing input or a damaged shard is refused by name.

use causarm::config::ExperimentConfig;
use causarm::{Experiment, ExperimentPlan, JobRun, Preset, Stage, no_progress, run, run_job, write_graph};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use tempfile::TempDir;

/// A new, empty directory under the system temp dir, named after `name`; removed on drop.
fn out(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-jobs-{name}-")).tempdir().unwrap()
}

/// Experiment 2's smoke config made smaller still (three shards), written as `tiny.toml`.
fn tiny_config(root: &Path) -> PathBuf {
    let ExperimentConfig::Two(mut c) = ExperimentConfig::new(Experiment::Two, Preset::Smoke, 3).unwrap() else {
        unreachable!()
    };
    c.datagen.episodes = 12;
    c.datagen.episodes_per_shard = 5;
    c.routine.steps_per_episode = 200;
    c.models.fm_train.epochs = 2;
    c.models.explain.rows = 12;
    c.models.explain.background_rows = 20;
    let path = root.join("tiny.toml");
    std::fs::write(&path, ExperimentConfig::Two(c).to_toml()).unwrap();
    path
}

/// Every file under `dir`, relative to it.
fn files(dir: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    out
}

/// The metrics of a run's `metrics.json`, timings (keys ending in `_s`) left out.
fn metrics(dir: &Path) -> serde_json::Value {
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    let metrics = m["metrics"].as_object_mut().unwrap();
    metrics.retain(|k, _| !k.ends_with("_s"));
    m["metrics"].take()
}

#[test]
fn experiment_2_job_by_job_is_the_local_run_and_each_job_writes_what_it_declares() {
    let tmp = out("graph");
    let root = tmp.path();
    let config = tiny_config(root);
    let local = ExperimentPlan::from_config_file(Experiment::Two, &config, Stage::All, &root.join("local")).unwrap();
    run(&local, &no_progress).unwrap();
    let plan = ExperimentPlan::from_config_file(Experiment::Two, &config, Stage::All, &root.join("jobs")).unwrap();
    let graph = write_graph(&plan).unwrap();
    assert_eq!(graph.jobs.iter().filter(|j| j.id.starts_with("data/shard-")).count(), 3);
    assert_eq!(graph.jobs.last().unwrap().id, "report");
    // Each job as soon as the jobs it declares are done, the latest listed first: a job that
    // reads anything it does not declare fails here.
    let mut order: Vec<&causarm::jobs::JobSpec> = Vec::new();
    while order.len() < graph.jobs.len() {
        let done = |id: &String| order.iter().any(|j| &j.id == id);
        let next = graph.jobs.iter().rev().find(|j| !done(&j.id) && j.after.iter().all(done)).unwrap();
        order.push(next);
    }
    assert_ne!(order.iter().map(|j| &j.id).collect::<Vec<_>>(), graph.jobs.iter().map(|j| &j.id).collect::<Vec<_>>());
    for job in order {
        let before = files(&plan.dir);
        assert_eq!(run_job(&plan.dir, &job.id, &no_progress).unwrap(), JobRun::Ran, "{}", job.id);
        for new in files(&plan.dir).difference(&before) {
            let writer = graph.writer_of(new).map(|j| j.id.as_str());
            assert_eq!(writer, Some(job.id.as_str()), "job {} wrote {new}, which it does not declare", job.id);
        }
        for w in &job.writes {
            assert!(plan.dir.join(w).exists(), "job {} did not write {w}", job.id);
        }
        let untouched = files(&plan.dir);
        assert_eq!(run_job(&plan.dir, &job.id, &no_progress).unwrap(), JobRun::AlreadyDone, "{}", job.id);
        assert_eq!(files(&plan.dir), untouched);
    }
    assert_eq!(graph.audit(&plan.dir), Vec::<String>::new());
    assert_eq!(graph.audit(&local.dir), Vec::<String>::new(), "the local run writes what the graph declares");
    let (a, b) = (files(&local.dir), files(&plan.dir));
    assert_eq!(a.iter().chain(["jobs.json".to_owned()].iter()).cloned().collect::<BTreeSet<_>>(), b);
    for f in a.iter().filter(|f| [".ckpt", ".parquet", ".npy", ".safetensors", ".svg"].iter().any(|e| f.ends_with(e))) {
        let same = std::fs::read(local.dir.join(f)).unwrap() == std::fs::read(plan.dir.join(f)).unwrap();
        assert!(same, "{f} differs between the local run and the job-by-job one");
    }
    assert_eq!(metrics(&local.dir), metrics(&plan.dir));
}

#[test]
fn an_unknown_job_a_missing_input_and_a_damaged_shard_are_refused_by_name() {
    let tmp = out("refused");
    let root = tmp.path();
    let plan =
        ExperimentPlan::from_config_file(Experiment::Two, &tiny_config(root), Stage::All, &root.join("run")).unwrap();
    let dir = &plan.dir;
    let err = |id: &str| format!("{:#}", run_job(dir, id, &no_progress).unwrap_err());
    let e = format!("{:#}", run_job(&root.join("nowhere"), "report", &no_progress).unwrap_err());
    assert!(e.contains("config.toml") && e.contains("causarm jobs"), "{e}");
    write_graph(&plan).unwrap();
    let e = err("fm/fold9");
    assert!(e.contains("no job `fm/fold9`"), "{e}");
    let e = err("fm/fold0");
    assert!(e.contains("data/manifest.json") && e.contains("data/merge"), "{e}");
    for shard in 0..3 {
        run_job(dir, &format!("data/shard-{shard}"), &no_progress).unwrap();
    }
    let shard = dir.join("data/shard-00001.parquet");
    let mut bytes = std::fs::read(&shard).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&shard, bytes).unwrap();
    let e = err("data/merge");
    assert!(e.contains("shard-00001.parquet") && e.contains("SHA-256"), "{e}");
    assert!(!dir.join("data/manifest.json").exists(), "a refused merge leaves no manifest");
    // The shard made again, the merge goes through; the FM record then waits for its folds.
    std::fs::remove_file(dir.join("data/stats/shard-00001.json")).unwrap();
    run_job(dir, "data/shard-1", &no_progress).unwrap();
    run_job(dir, "data/merge", &no_progress).unwrap();
    let e = err("fm");
    assert!(e.contains("fm-fold0") && e.contains("causarm job"), "{e}");
}
