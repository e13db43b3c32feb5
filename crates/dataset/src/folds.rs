//! k-fold splits that never shuffle rows: by whole episodes, or by contiguous blocks of one run.
//! Rows of one episode are correlated in time, so a row-level shuffle would leak the test set into
//! training.

use crate::error::{DatasetError, Result};
use causarm_layout::seed::SplitMix64;

/// One fold of a k-fold split, as sorted transition indices (into a [`crate::Transitions`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fold {
    /// The fold's number, `0..k`.
    pub index: usize,
    /// Indices to train on.
    pub train: Vec<usize>,
    /// Indices to test on.
    pub test: Vec<usize>,
}

/// One fold of an episode split: which episode ids are held out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeFold {
    /// The fold's number, `0..k`.
    pub index: usize,
    /// Episode ids to train on, sorted.
    pub train: Vec<u64>,
    /// Episode ids to test on, sorted.
    pub test: Vec<u64>,
}

/// Splits episodes into `k` folds: the distinct ids are shuffled with `seed` (SplitMix64 from
/// [`causarm_layout::seed`], fixed forever, and Fisher-Yates, so the split depends on nothing but
/// the ids and the seed), then cut into `k`
/// groups whose sizes differ by at most one. Each episode is tested in exactly one fold.
pub fn episode_folds(episodes: &[u64], k: usize, seed: u64) -> Result<Vec<EpisodeFold>> {
    let mut ids = episodes.to_vec();
    ids.sort_unstable();
    ids.dedup();
    if k < 2 || k > ids.len() {
        return Err(DatasetError::InvalidArgument(format!(
            "{k} folds over {} episodes: need 2 <= k <= episodes",
            ids.len()
        )));
    }
    let mut rng = SplitMix64::new(seed);
    for i in (1..ids.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        ids.swap(i, j);
    }
    let n = ids.len();
    Ok((0..k)
        .map(|f| {
            let (lo, hi) = (f * n / k, (f + 1) * n / k);
            let mut test = ids[lo..hi].to_vec();
            let mut train: Vec<u64> = ids[..lo].iter().chain(&ids[hi..]).copied().collect();
            test.sort_unstable();
            train.sort_unstable();
            EpisodeFold { index: f, train, test }
        })
        .collect())
}

/// [`episode_folds`] mapped onto transitions, given each transition's episode id.
pub(crate) fn transition_episode_folds(episode_of: &[u64], k: usize, seed: u64) -> Result<Vec<Fold>> {
    let folds = episode_folds(episode_of, k, seed)?;
    Ok(folds
        .into_iter()
        .map(|f| {
            let (mut train, mut test) = (Vec::new(), Vec::new());
            for (i, e) in episode_of.iter().enumerate() {
                if f.test.binary_search(e).is_ok() { test.push(i) } else { train.push(i) }
            }
            Fold { index: f.index, train, test }
        })
        .collect())
}

/// Splits `n` consecutive transitions (e.g. one long babbling episode) into `k` contiguous test
/// blocks, in order; each fold trains on the rest minus `gap` transitions on either side of its
/// test block, so that neighbours of test rows (nearly the same state) are not trained on.
pub fn block_folds(n: usize, k: usize, gap: usize) -> Result<Vec<Fold>> {
    if k < 2 || k > n {
        return Err(DatasetError::InvalidArgument(format!("{k} block folds over {n} transitions: need 2 <= k <= n")));
    }
    Ok((0..k)
        .map(|f| {
            let (lo, hi) = (f * n / k, (f + 1) * n / k);
            let train = (0..lo.saturating_sub(gap)).chain((hi + gap).min(n)..n).collect();
            Fold { index: f, train, test: (lo..hi).collect() }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episode_folds_are_pinned() {
        // The split of experiment runs must never change: these test sets were computed once
        // (independently, in Python) and are fixed forever.
        let tests = |n: u64, k: usize, seed: u64| -> Vec<Vec<u64>> {
            let ids: Vec<u64> = (0..n).collect();
            episode_folds(&ids, k, seed).unwrap().into_iter().map(|f| f.test).collect()
        };
        assert_eq!(tests(12, 3, 42), [vec![6, 7, 9, 10], vec![2, 3, 4, 11], vec![0, 1, 5, 8]]);
        assert_eq!(
            tests(50, 5, 7),
            [
                vec![11, 14, 16, 19, 23, 27, 29, 39, 40, 49],
                vec![0, 2, 6, 9, 10, 15, 24, 25, 44, 48],
                vec![7, 12, 13, 17, 20, 26, 28, 35, 36, 38],
                vec![1, 3, 5, 8, 21, 22, 32, 33, 42, 47],
                vec![4, 18, 30, 31, 34, 37, 41, 43, 45, 46],
            ]
        );
    }
}
