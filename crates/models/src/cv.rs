//! k-fold cross-validation over folds that never split an episode (or a block of one long run).

use crate::error::{ModelError, Result, no_such_group};
use crate::metrics::Metrics;
use crate::trainer::TrainReport;
use causarm_dataset::{Fold, Transitions};
use causarm_layout::seed::{SeedStream, derive_seed};
use causarm_layout::stats::mean_std;
use serde::{Deserialize, Serialize};

/// How to cut transitions into folds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum FoldSplit {
    /// Whole episodes, shuffled with `seed` ([`Transitions::episode_folds`]).
    Episodes {
        /// Number of folds.
        k: usize,
        /// Shuffles the episodes.
        seed: u64,
    },
    /// Contiguous blocks of transitions, `gap` transitions left out on either side of each test
    /// block ([`Transitions::block_folds`]).
    Blocks {
        /// Number of folds.
        k: usize,
        /// Transitions dropped from training beside each test block.
        gap: usize,
    },
}

impl FoldSplit {
    /// The thesis's 5-fold split by episode.
    pub fn five_by_episode(seed: u64) -> Self {
        FoldSplit::Episodes { k: 5, seed }
    }

    /// The folds of `data`.
    pub fn folds(&self, data: &Transitions) -> Result<Vec<Fold>> {
        Ok(match *self {
            FoldSplit::Episodes { k, seed } => data.episode_folds(k, seed)?,
            FoldSplit::Blocks { k, gap } => data.block_folds(k, gap)?,
        })
    }
}

/// The training seed of fold `fold` of a run seeded `seed`: [`derive_seed`] of the fold stream,
/// distinct per fold, and independent of which other folds run or in which order.
pub fn fold_seed(seed: u64, fold: usize) -> u64 {
    derive_seed(seed, SeedStream::Fold, fold as u64)
}

/// Runs `f(0..n)` as `n` independent jobs, `workers` at a time, and returns the results in job
/// order (the first error, if any, in job order too).
///
/// Each worker is a thread with its own rayon pool: of one thread when there are at least as many
/// jobs as workers (jobs side by side scale with the cores better than one job's kernels split
/// over them), and of the spare threads shared out when there are fewer jobs (one job alone on two
/// workers runs its kernels on both). A job's result does not depend on its threads (training is
/// deterministic whatever the thread count), so neither does the output.
pub fn run_jobs<T: Send, E: Send>(
    n: usize,
    workers: usize,
    f: impl Fn(usize) -> std::result::Result<T, E> + Sync,
) -> std::result::Result<Vec<T>, E> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let threads = workers.max(1);
    let workers = threads.min(n.max(1));
    let per_worker = threads / workers;
    let next = AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let slots: Mutex<Vec<Option<std::result::Result<T, E>>>> = Mutex::new((0..n).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                let pool =
                    rayon::ThreadPoolBuilder::new().num_threads(per_worker).build().expect("a worker's rayon pool");
                loop {
                    // After a failure no new job starts; those running finish.
                    if failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let result = pool.install(|| f(i));
                    if result.is_err() {
                        failed.store(true, Ordering::Relaxed);
                    }
                    slots.lock().expect("no worker panicked holding the lock")[i] = Some(result);
                }
            });
        }
    });
    let slots = slots.into_inner().expect("no worker panicked holding the lock");
    let mut out = Vec::with_capacity(n);
    for slot in slots {
        match slot {
            Some(Ok(v)) => out.push(v),
            Some(Err(e)) => return Err(e),
            // Jobs start in index order and stop starting only after one failed, so every job
            // that never ran comes after a failed one, which returned above.
            None => unreachable!("a job was skipped although none before it failed"),
        }
    }
    Ok(out)
}

/// Checks a fold's indices against `data` and cuts out its (train, test) transitions.
pub fn fold_data(data: &Transitions, fold: &Fold) -> Result<(Transitions, Transitions)> {
    if let Some(&bad) = fold.train.iter().chain(&fold.test).find(|&&i| i >= data.len()) {
        return Err(ModelError::Shape {
            what: format!("fold {} index (exclusive bound)", fold.index),
            expected: data.len(),
            got: bad,
        });
    }
    Ok((data.select(&fold.train), data.select(&fold.test)))
}

/// Runs `f(fold, train, test)` on each fold, [`cpu_threads`](crate::cpu_threads) folds at a time
/// (see [`run_jobs`]), and collects the results in fold order.
pub fn cross_validate<T: Send>(
    data: &Transitions,
    folds: &[Fold],
    f: impl Fn(&Fold, &Transitions, &Transitions) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    if folds.is_empty() {
        return Err(ModelError::Empty("no folds".into()));
    }
    run_jobs(folds.len(), crate::cpu_threads(), |i| {
        let fold = &folds[i];
        let (train, test) = fold_data(data, fold)?;
        tracing::info!(fold = fold.index, train = train.len(), test = test.len(), "fold");
        f(fold, &train, &test)
    })
}

/// One group's error across folds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupSummary {
    /// The group.
    pub group: String,
    /// Its unit.
    pub unit: String,
    /// The mean over folds of the test MAE.
    pub mean_mae: f64,
    /// The (population) standard deviation over folds of the test MAE.
    pub std_mae: f64,
    /// Each fold's test MAE.
    pub fold_mae: Vec<f64>,
}

/// The outcome of a cross-validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvReport {
    /// Each fold's test metrics.
    pub folds: Vec<Metrics>,
    /// Each fold's training report.
    pub training: Vec<TrainReport>,
    /// Per group, across folds.
    pub summary: Vec<GroupSummary>,
}

impl CvReport {
    /// Summarises per-fold metrics (which must list the same groups).
    pub fn new(folds: Vec<Metrics>, training: Vec<TrainReport>) -> Self {
        let summary = folds
            .first()
            .map(|first| {
                first
                    .groups
                    .iter()
                    .enumerate()
                    .map(|(gi, g)| {
                        let fold_mae: Vec<f64> = folds.iter().map(|m| m.groups[gi].mae).collect();
                        let (mean_mae, std_mae) = mean_std(&fold_mae);
                        GroupSummary { group: g.group.clone(), unit: g.unit.clone(), mean_mae, std_mae, fold_mae }
                    })
                    .collect()
            })
            .unwrap_or_default();
        CvReport { folds, training, summary }
    }

    /// The summary of the group of that name, or [`ModelError::NoSuchGroup`] naming it.
    pub fn group(&self, name: &str) -> Result<&GroupSummary> {
        self.summary.iter().find(|g| g.group == name).ok_or_else(|| {
            no_such_group(name, "the cross-validation summary", self.summary.iter().map(|g| g.group.as_str()))
        })
    }
}
