//! Experiment 3's figures computed from its results, for the report and the figures alike:
//! success and step error by trajectory length, the best trajectory-model variant, a run by
//! planner and mode.

use super::planning::{EpisodeRun, PlanRun, PlannerKind, RunMode};
use super::stages::Results;
use super::tm::TmRun;

/// Width of the trajectory-length bins (recorded steps `T`).
pub(super) const BIN_STEPS: usize = 4;

/// The test episodes of a run whose length is in `lo..=hi`.
pub(super) fn in_bin(run: &PlanRun, lo: usize, hi: usize) -> impl Iterator<Item = &EpisodeRun> {
    run.episodes.iter().filter(move |e| (lo..=hi).contains(&e.length))
}

/// The success rate of a run's episodes of length `lo..=hi` (`None` if there are none).
pub(super) fn bin_success(run: &PlanRun, lo: usize, hi: usize) -> Option<f64> {
    let (n, ok) = in_bin(run, lo, hi).fold((0, 0), |(n, ok), e| (n + 1, ok + usize::from(e.success)));
    (n > 0).then(|| ok as f64 / n as f64)
}

/// The mean per-step effector distance from the plan of a run's episodes of length `lo..=hi`.
pub(super) fn bin_step_error(run: &PlanRun, lo: usize, hi: usize) -> Option<f64> {
    let errors: Vec<f64> =
        in_bin(run, lo, hi).filter_map(|e| e.effector_step_error_m).filter(|e| e.is_finite()).collect();
    (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64)
}

/// Bins of [`BIN_STEPS`] recorded steps covering the executed episodes' lengths.
pub(super) fn length_bins(runs: &[PlanRun]) -> Vec<(usize, usize)> {
    let lengths = runs.iter().flat_map(|r| r.episodes.iter().map(|e| e.length));
    let (Some(min), Some(max)) = (lengths.clone().min(), lengths.max()) else { return vec![] };
    let first = min / BIN_STEPS * BIN_STEPS;
    (first..=max).step_by(BIN_STEPS).map(|lo| (lo, lo + BIN_STEPS - 1)).collect()
}

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The variant whose plans succeed most often in closed loop (ties: the lower test loss).
pub(super) fn best_variant(results: &Results) -> Option<&TmRun> {
    let closed = |v: &TmRun| {
        results
            .plans
            .runs
            .iter()
            .find(|r| r.planner == PlannerKind::Tm(v.name.clone()) && r.mode == RunMode::Closed)
            .map_or(0.0, PlanRun::success_rate)
    };
    results
        .tm
        .variants
        .iter()
        .max_by(|a, b| closed(a).total_cmp(&closed(b)).then(b.test.loss().total_cmp(&a.test.loss())))
}

pub(super) fn run_of<'a>(results: &'a Results, planner: &PlannerKind, mode: RunMode) -> Option<&'a PlanRun> {
    results.plans.runs.iter().find(|r| &r.planner == planner && r.mode == mode)
}
