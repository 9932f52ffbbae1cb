//! Anderson acceleration of a fixed-point iteration `x ← G(x)`, for quasi-static settling.
//!
//! A settle is a fixed-point iteration: `G(x)` is the pose one time step after resting at pose
//! `x`, and the equilibrium is the `x` with `G(x) = x`. Stepping converges linearly, and where the
//! skin is near a fold (the forehead above a brow pad raised 12 mm) the slowest mode shrinks by
//! only about 12 % a step: measured on the default face, the last DOF to settle was one of the two
//! vertices above the outer brow pads in 151 of 160 final steps.
//!
//! Anderson mixing (type II, memory `m`) keeps the last `m` differences of the iterates and of
//! their residuals `f = G(x) - x` and takes as the next iterate the combination of the last `G`
//! values whose linearised residual is least (a least-squares problem with `m` unknowns). For a
//! linear map it is a Krylov method (it finds the slow mode in a few iterations instead of
//! creeping along it); for the skin it is a secant method. It never changes what a fixed point
//! is: the settle still ends only where one plain step from rest moves no DOF more than the
//! tolerance. Three safeguards keep it from doing worse than plain stepping:
//! - when the residual grows, the history is dropped and the plain step taken;
//! - a mixed pose is never more than [`STEP_CAP`] residuals from the plain one (nearly parallel
//!   differences would otherwise throw the skin metres away);
//! - the MuJoCo step solves to a relative tolerance, so near a tight criterion `G` is noisy and
//!   the residual can stall; when it has not improved for `memory + STALL_EXTRA` iterations the mixer
//!   reports it ([`AndersonMixer::next`] returns `false`) and the settle steps plainly from there
//!   (measured at 1 µm: without this 3 of 17 brow settles never converged).
//!
//! Nothing here knows MuJoCo: the mixer sees vectors.

use nalgebra::{DMatrix, DVector};

/// The mixing history of one settle.
#[derive(Clone, Debug)]
pub struct AndersonMixer {
    memory: usize,
    /// The last `memory + 1` values of `G(x)` and of the residual `G(x) - x`, oldest first.
    g_hist: Vec<Vec<f64>>,
    f_hist: Vec<Vec<f64>>,
    /// Euclidean norm of the smallest residual since the history was last dropped.
    best_norm: f64,
    /// Smallest largest-component residual so far, and iterations since it last improved.
    best_max: f64,
    stalled_for: usize,
}

/// Mixing is abandoned (history dropped, plain step taken) when a residual exceeds the smallest
/// one seen since the last restart by this factor.
const GROWTH_LIMIT: f64 = 2.0;

/// Mixing stops when the largest residual component has not improved for `memory` + this many
/// iterations.
pub const STALL_EXTRA: usize = 6;

/// A mixed iterate lies within this many largest-component residuals of the plain one.
pub const STEP_CAP: f64 = 100.0;

/// Relative singular-value cut-off of the least-squares problem (nearly parallel differences).
const RCOND: f64 = 1e-10;

impl AndersonMixer {
    /// A mixer keeping `memory` differences (`memory = 0`: plain fixed-point iteration).
    pub fn new(memory: usize) -> Self {
        AndersonMixer {
            memory,
            g_hist: Vec::new(),
            f_hist: Vec::new(),
            best_norm: f64::INFINITY,
            best_max: f64::INFINITY,
            stalled_for: 0,
        }
    }

    /// The next iterate after `x`, whose image is `g = G(x)`: written into `x`. Returns `false`
    /// once the residual has stalled (see the module docs); `x` is then `g`, the plain step.
    pub fn next(&mut self, x: &mut [f64], g: &[f64]) -> bool {
        let f: Vec<f64> = g.iter().zip(x.iter()).map(|(g, x)| g - x).collect();
        let norm = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        let max = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if max < self.best_max {
            self.best_max = max;
            self.stalled_for = 0;
        } else {
            self.stalled_for += 1;
        }
        if self.memory == 0 || self.stalled_for > self.memory + STALL_EXTRA {
            x.copy_from_slice(g);
            return self.memory == 0;
        }
        if norm > GROWTH_LIMIT * self.best_norm {
            self.clear();
            self.best_norm = norm;
        }
        self.best_norm = self.best_norm.min(norm);
        self.g_hist.push(g.to_vec());
        self.f_hist.push(f);
        if self.f_hist.len() > self.memory + 1 {
            self.g_hist.remove(0);
            self.f_hist.remove(0);
        }
        let k = self.f_hist.len() - 1;
        if k == 0 {
            x.copy_from_slice(g);
            return true;
        }
        let n = g.len();
        let df = DMatrix::from_fn(n, k, |r, c| self.f_hist[c + 1][r] - self.f_hist[c][r]);
        let rhs = DVector::from_column_slice(&self.f_hist[k]);
        let gamma = match df.svd(true, true).solve(&rhs, RCOND) {
            Ok(gm) if gm.iter().all(|v| v.is_finite()) => gm,
            _ => {
                self.clear();
                x.copy_from_slice(g);
                return true;
            }
        };
        let mut shift = 0.0f64;
        for (r, xr) in x.iter_mut().enumerate() {
            let mut v = g[r];
            for c in 0..k {
                v -= gamma[c] * (self.g_hist[c + 1][r] - self.g_hist[c][r]);
            }
            shift = shift.max((v - g[r]).abs());
            *xr = v;
        }
        if shift.is_nan() || shift > STEP_CAP * max {
            self.clear();
            x.copy_from_slice(g);
        }
        true
    }

    fn clear(&mut self) {
        self.g_hist.clear();
        self.f_hist.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear contraction `G(x) = A x + b` with one slow mode (eigenvalue 0.95) and fast ones;
    /// returns the iterations to reach `|G(x) - x|∞ < tol` and the final x.
    fn iterate(memory: usize, tol: f64) -> (usize, Vec<f64>) {
        let rates = [0.95, 0.5, 0.3, -0.2, 0.1];
        let b = [1.0, -2.0, 0.5, 3.0, -1.0];
        let g_of = |x: &[f64]| -> Vec<f64> {
            // A = Q diag(rates) Qᵀ with Q a fixed rotation mixing the coordinates.
            let c = 0.8f64;
            let s = 0.6f64;
            let rot = |v: &[f64]| {
                let mut w = v.to_vec();
                for i in 0..w.len() - 1 {
                    let (a, bb) = (w[i], w[i + 1]);
                    w[i] = c * a - s * bb;
                    w[i + 1] = s * a + c * bb;
                }
                w
            };
            let rot_t = |v: &[f64]| {
                let mut w = v.to_vec();
                for i in (0..w.len() - 1).rev() {
                    let (a, bb) = (w[i], w[i + 1]);
                    w[i] = c * a + s * bb;
                    w[i + 1] = -s * a + c * bb;
                }
                w
            };
            let y = rot_t(x);
            let z: Vec<f64> = y.iter().zip(rates).map(|(v, r)| v * r).collect();
            rot(&z).iter().zip(b).map(|(v, b)| v + b).collect()
        };
        let mut x = vec![0.0; 5];
        let mut mixer = AndersonMixer::new(memory);
        for k in 1..=10_000 {
            let g = g_of(&x);
            let res = g
                .iter()
                .zip(&x)
                .fold(0.0f64, |m, (g, x)| m.max((g - x).abs()));
            if res < tol {
                return (k, g);
            }
            mixer.next(&mut x, &g);
        }
        (usize::MAX, x)
    }

    #[test]
    fn mixing_finds_the_same_fixed_point_in_fewer_iterations_than_plain_stepping() {
        let (plain_n, plain_x) = iterate(0, 1e-9);
        let (mixed_n, mixed_x) = iterate(3, 1e-9);
        assert!(plain_n < usize::MAX && mixed_n < usize::MAX);
        assert!(
            mixed_n * 4 < plain_n,
            "mixed {mixed_n} vs plain {plain_n} iterations"
        );
        for (a, b) in plain_x.iter().zip(&mixed_x) {
            assert!((a - b).abs() < 1e-6, "{plain_x:?} vs {mixed_x:?}");
        }
    }

    #[test]
    fn a_residual_that_never_shrinks_stops_the_mixing_without_throwing_the_iterate_away() {
        // G(x) = x + drift, with a little deterministic noise: no fixed point, the residual
        // never improves much. The mixer must give up (return false) within
        // memory + STALL_EXTRA + 1 calls, and never move x further than STEP_CAP residuals from
        // the plain step.
        let mut mixer = AndersonMixer::new(3);
        let mut x = vec![0.0; 4];
        let mut gave_up_at = None;
        for k in 0..20 {
            let noise = 1e-9 * ((k * 7919) % 13) as f64;
            let g: Vec<f64> = x.iter().map(|v| v + 1e-6 + noise).collect();
            let before = x.clone();
            let more = mixer.next(&mut x, &g);
            let moved = x
                .iter()
                .zip(&before)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(moved <= (STEP_CAP + 1.0) * 2e-6, "step {k} moved {moved}");
            if !more {
                gave_up_at = Some(k);
                break;
            }
        }
        let at = gave_up_at.expect("the mixer never noticed the stall");
        assert!(at <= 3 + STALL_EXTRA + 1, "gave up only at call {at}");
    }

    #[test]
    fn memory_zero_is_plain_fixed_point_iteration() {
        let mut mixer = AndersonMixer::new(0);
        let mut x = vec![1.0, 2.0];
        mixer.next(&mut x, &[3.0, 4.0]);
        assert_eq!(x, vec![3.0, 4.0]);
        mixer.next(&mut x, &[5.0, 7.0]);
        assert_eq!(x, vec![5.0, 7.0]);
    }
}
