//! The one train / validation / test split of the project, by sample index.
//!
//! Every command that learns or evaluates (ETM-INV, ETM, the EDM trained on a dataset's frames,
//! `eval etm`, `experiment sim2real`, `experiment paper`) asks [`split_of`] which split a sample
//! belongs to. The answer depends on the sample's index alone, not on the dataset's size, the
//! order the samples were read in, or a seed: a sample that is test data for one command is
//! test data for all of them, so nothing can train on another command's test frames.
//!
//! The index is hashed (SplitMix64's finaliser, a fixed bijection of `u64`), so the three splits
//! interleave evenly over any range of indices: 70 % train, 10 % validation, 20 % test.

use serde::{Deserialize, Serialize};

/// Which part of the data a sample belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Fits parameters.
    Train,
    /// Chooses hyperparameters and early-stopping epochs.
    Validation,
    /// Reported only; never trains or selects anything.
    Test,
}

/// Percent of samples in the train split.
pub const TRAIN_PERCENT: u64 = 70;
/// Percent of samples in the validation split (after the train split).
pub const VALIDATION_PERCENT: u64 = 10;

fn mix(mut z: u64) -> u64 {
    // SplitMix64's output function (Steele, Lea, Flood 2014): a bijection with good avalanche.
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The split of the sample with this index (a dataset's sample index, or a faces set's face index).
pub fn split_of(sample_index: u64) -> Split {
    let bucket = mix(sample_index) % 100;
    if bucket < TRAIN_PERCENT {
        Split::Train
    } else if bucket < TRAIN_PERCENT + VALIDATION_PERCENT {
        Split::Validation
    } else {
        Split::Test
    }
}

/// Positions (into `indices`) of the samples in `split`, in order.
pub fn positions(indices: &[u64], split: Split) -> Vec<usize> {
    indices
        .iter()
        .enumerate()
        .filter(|(_, i)| split_of(**i) == split)
        .map(|(p, _)| p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_fractions_are_near_70_10_20_on_any_range() {
        for start in [0u64, 1000, 1 << 40] {
            let n = 10_000u64;
            let mut counts = [0usize; 3];
            for i in start..start + n {
                counts[split_of(i) as usize] += 1;
            }
            let frac = |c: usize| c as f64 / n as f64;
            assert!((frac(counts[0]) - 0.70).abs() < 0.02, "{counts:?}");
            assert!((frac(counts[1]) - 0.10).abs() < 0.02, "{counts:?}");
            assert!((frac(counts[2]) - 0.20).abs() < 0.02, "{counts:?}");
        }
    }

    #[test]
    fn split_depends_on_the_index_not_on_its_position() {
        let a: Vec<u64> = (0..500).collect();
        let b: Vec<u64> = (0..500).rev().collect();
        let ta: Vec<u64> = positions(&a, Split::Test).iter().map(|p| a[*p]).collect();
        let mut tb: Vec<u64> = positions(&b, Split::Test).iter().map(|p| b[*p]).collect();
        tb.sort_unstable();
        assert_eq!(ta, tb);
        assert!(!ta.is_empty());
    }

    #[test]
    fn splits_are_disjoint_and_cover_every_index() {
        let idx: Vec<u64> = (0..2000).collect();
        let mut all: Vec<usize> = [Split::Train, Split::Validation, Split::Test]
            .iter()
            .flat_map(|s| positions(&idx, *s))
            .collect();
        all.sort_unstable();
        assert_eq!(all, (0..2000).collect::<Vec<_>>());
    }
}
