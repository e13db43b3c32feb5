//! Seed derivation: the one place where a run seed becomes the seeds of its parts (episodes,
//! folds, ...), so that no thread count or order changes them and no two streams collide.
//!
//! Everything is SplitMix64 (Steele, Lea and Flood; Vigna's constants): tiny, well mixed, and fixed
//! forever, so derived seeds do not change with a dependency's version.
//!
//! ```
//! use causarm_layout::seed::{SeedStream, SplitMix64, derive_seed};
//!
//! // Episode 3 of a run seeded 7 gets a seed of its own, whatever else runs.
//! let s = derive_seed(7, SeedStream::Episode, 3);
//! assert_ne!(s, derive_seed(7, SeedStream::Episode, 4));
//! assert_ne!(s, derive_seed(7, SeedStream::Fold, 3));
//!
//! // The generator's first output for seed 0 (Vigna's reference implementation).
//! assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
//! ```

/// The golden-ratio increment of SplitMix64, `2^64 / phi`.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function: a bijection of `u64` that mixes every input bit into every output
/// bit.
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The SplitMix64 generator: a counter stepped by [`GOLDEN_GAMMA`], passed through [`mix64`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The next output.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix64(self.state)
    }
}

/// What a derived seed is for. Each stream has its own salt, so the seed of episode `i` and the
/// seed of fold `i` of the same run are unrelated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SeedStream {
    /// One episode of data generation (index: the episode).
    Episode,
    /// The training of one cross-validation fold (index: the fold).
    Fold,
    /// One fresh planning goal, drawn apart from every recorded episode (index: the goal).
    FreshGoal,
}

impl SeedStream {
    /// The constant added to the scaled index before mixing. The values are those the project
    /// shipped with (episode seeds since the first dataset, fold seeds since the first
    /// cross-validation), so that existing runs reproduce bit for bit.
    pub const fn salt(self) -> u64 {
        match self {
            SeedStream::Episode => 0xD1B5_4A32_D192_ED03,
            SeedStream::Fold => GOLDEN_GAMMA,
            SeedStream::FreshGoal => 0x6672_6573_685F_676F,
        }
    }
}

/// The seed of part `index` of `stream` in a run seeded `seed`:
/// `mix64(seed ^ (index * GOLDEN_GAMMA + salt))`, all arithmetic wrapping.
pub const fn derive_seed(seed: u64, stream: SeedStream, index: u64) -> u64 {
    mix64(seed ^ index.wrapping_mul(GOLDEN_GAMMA).wrapping_add(stream.salt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_matches_the_reference_sequence() {
        // Vigna's splitmix64.c, seed 0.
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn fold_seeds_are_the_shipped_formula() {
        // The models crate's fold seeds were mix64(seed ^ (fold + 1) * GOLDEN_GAMMA).
        for (seed, fold) in [(0u64, 0u64), (5, 3), (u64::MAX, 7)] {
            let old = mix64(seed ^ (fold + 1).wrapping_mul(GOLDEN_GAMMA));
            assert_eq!(derive_seed(seed, SeedStream::Fold, fold), old);
        }
    }

    #[test]
    fn streams_and_indices_give_distinct_seeds() {
        let mut seen = std::collections::BTreeSet::new();
        for stream in [SeedStream::Episode, SeedStream::Fold, SeedStream::FreshGoal] {
            for i in 0..1000 {
                assert!(seen.insert(derive_seed(42, stream, i)));
            }
        }
    }
}
