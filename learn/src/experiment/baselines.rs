//! The trivial baselines of `experiment sim2real`'s table: what an arm has to beat to have
//! learnt anything from its k samples. None trains a network or chooses anything, so none has a
//! seed:
//! - **zeros**: `e = 0`, the neutral face (every AU at rest, the jaw closed);
//! - **mean**: the mean `e` of the training samples;
//! - **nearest neighbour**: the `e` of the training sample whose command `a` is nearest
//!   (Euclidean, the first such sample on a tie).
//!
//! The training samples are the k variant samples (all of them: a baseline has no learning rate
//! to validate), and at k = 0 the twin's pretraining samples, the only ones an arm has there.

use super::arms::Pairs;
use crate::error::{Result, invalid};

/// One baseline predictor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    Zeros,
    Mean,
    Nearest,
}

impl Baseline {
    /// Every baseline, in the table's order.
    pub const ALL: [Baseline; 3] = [Baseline::Zeros, Baseline::Mean, Baseline::Nearest];

    /// The row's name in the report.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Zeros => "baseline: zeros",
            Baseline::Mean => "baseline: mean e of the training samples",
            Baseline::Nearest => "baseline: nearest neighbour in a",
        }
    }

    /// Its prediction of `e` for each command of `a`, from the training samples `train`.
    /// Errors: no training samples (nothing to take a mean, a neighbour or `e`'s size from).
    pub fn predict(self, train: &Pairs, a: &[Vec<f32>]) -> Result<Vec<Vec<f32>>> {
        if train.is_empty() {
            return Err(invalid!(
                "the {} baseline needs training samples",
                self.name()
            ));
        }
        Ok(match self {
            Baseline::Zeros => {
                let d = train.e[0].len();
                vec![vec![0.0; d]; a.len()]
            }
            Baseline::Mean => {
                let m = mean_e(train);
                vec![m; a.len()]
            }
            Baseline::Nearest => a
                .iter()
                .map(|q| train.e[nearest(&train.a, q)].clone())
                .collect(),
        })
    }
}

/// The mean of `p.e`, summed in f64 in sample order.
fn mean_e(p: &Pairs) -> Vec<f32> {
    let d = p.e.first().map_or(0, Vec::len);
    let mut s = vec![0.0f64; d];
    for e in &p.e {
        for (acc, x) in s.iter_mut().zip(e) {
            *acc += f64::from(*x);
        }
    }
    let n = p.len().max(1) as f64;
    s.into_iter().map(|x| (x / n) as f32).collect()
}

/// Position of the command in `a` nearest to `q` (squared Euclidean distance in f64; the first on
/// a tie). `a` must not be empty.
fn nearest(a: &[Vec<f32>], q: &[f32]) -> usize {
    let mut best = (0usize, f64::INFINITY);
    for (i, x) in a.iter().enumerate() {
        let d: f64 = x
            .iter()
            .zip(q)
            .map(|(u, v)| (f64::from(*u) - f64::from(*v)).powi(2))
            .sum();
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn train() -> Pairs {
        Pairs {
            index: vec![0, 1, 2],
            a: vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]],
            e: vec![
                vec![1.0, 2.0, 3.0],
                vec![4.0, 5.0, 6.0],
                vec![7.0, 8.0, 9.0],
            ],
        }
    }

    #[test]
    fn nearest_neighbour_returns_the_exact_target_of_a_training_command() {
        let t = train();
        let p = Baseline::Nearest.predict(&t, &t.a).unwrap();
        assert_eq!(p, t.e, "a test command in the training set gets its own e");
        // Off the training commands: the nearest one's e, the first on a tie.
        let p = Baseline::Nearest
            .predict(&t, &[vec![0.9, 0.2], vec![0.5, 0.5], vec![0.1, 0.8]])
            .unwrap();
        assert_eq!(
            p,
            vec![t.e[1].clone(), t.e[0].clone(), t.e[2].clone()],
            "(0.5, 0.5) is as far from all three: the first"
        );
        let p = Baseline::Nearest.predict(&t, &[vec![0.5, 0.0]]).unwrap();
        assert_eq!(p, vec![t.e[0].clone()], "tie between 0 and 1: the first");
    }

    #[test]
    fn mean_and_zeros_ignore_the_command() {
        let t = train();
        let q = [vec![0.3, 0.3], vec![5.0, -1.0]];
        let m = Baseline::Mean.predict(&t, &q).unwrap();
        assert_eq!(m, vec![vec![4.0, 5.0, 6.0]; 2]);
        let z = Baseline::Zeros.predict(&t, &q).unwrap();
        assert_eq!(z, vec![vec![0.0; 3]; 2]);
    }

    #[test]
    fn no_training_samples_is_an_error_not_a_panic() {
        for b in Baseline::ALL {
            assert!(b.predict(&Pairs::default(), &[vec![0.0]]).is_err());
        }
    }
}
