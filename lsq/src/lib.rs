//! The project's one least-squares solver: Levenberg-Marquardt, with a log of every iteration.
//! The head model's landmark fit (`facetwin-models`) and `identify` (`facetwin-collect`, its
//! camera-only fit and its fit over twin simulations) all run it.
//!
//! **What it does**: one iteration ([`iterate`]) tries damped steps from the current point until
//! one lowers the cost or [`Options::trials`] are spent. A step that cannot be solved (the
//! damped normal matrix is not positive definite) raises the damping by
//! [`Options::singular_factor`]; one that does not lower the cost, or cannot be evaluated,
//! by [`Options::reject_factor`]; the first that lowers it is accepted and the damping falls
//! ([`Options::accept`], never below [`Options::lambda_floor`]). The fit stops when no step was
//! accepted or the accepted decrease is too small ([`Stop`]). Every iteration returns an
//! [`Iteration`]: the costs before and after, the damping after, whether a step was accepted,
//! its norm, how many trials it took.
//!
//! **What the caller provides** ([`Trials`], [`Problem`]): the step at a damping (usually one of
//! the kernels of [`normal`], from a Jacobian the caller computed), the cost of a candidate, and
//! what accepting it means. The solver never sees parameters, residuals or Jacobians itself, so
//! a problem may project its candidates onto bounds (the fit's action units), refit part of them
//! while evaluating (identify's camera after each trial simulation), or fail to evaluate one (a
//! simulation that does not settle).
//!
//! **Who drives the loop**: [`minimise`] runs whole fits (linearise, iterate, until done or
//! [`Options::max_iterations`]). A caller whose Jacobian is expensive and whose state is
//! checkpointed between iterations (identify's, one twin simulation per parameter) computes the
//! Jacobian itself and calls [`iterate`] once per iteration, keeping the damping in its checkpoint.
//!
//! **Why the rules are options**: each caller's numbers were fixed before the solvers were
//! merged, and merging changed none of them, bit for bit. So the damping schedule, the shrink on
//! acceptance (`λ·0.3` and `λ/3` are not the same float), the number of trials and the stopping
//! rule are each caller's [`Options`], not one schedule for all.
//!
//! **Where it lives**: a crate of its own, depending on nalgebra and serde only, because its
//! callers are `facetwin-models` (which depends on `facetwin-mjcf` alone) and `facetwin-collect`
//! (which must not depend on `facetwin-models`); `facetwin-mjcf` is the robot's description, not
//! a numerics library. Not here: residuals, Jacobians (analytic or by finite differences),
//! parameter spaces, priors, bounds, checkpoints; nothing of the robot, the head model or
//! MuJoCo. No operation here fails: a step that cannot be solved or evaluated is a rejected
//! trial, so there is no error type.

pub mod normal;

use serde::{Deserialize, Serialize};

/// How the damping falls when a step is accepted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shrink {
    /// `λ · f`.
    Times(f64),
    /// `λ / d`.
    DividedBy(f64),
}

impl Shrink {
    fn apply(self, lambda: f64) -> f64 {
        match self {
            Self::Times(f) => lambda * f,
            Self::DividedBy(d) => lambda / d,
        }
    }
}

/// When an iteration that accepted a step ends the fit (one that accepted none always does).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Stop {
    /// Done when `(before − after) / max(before, floor) < tolerance`.
    RelativeDecrease { tolerance: f64, floor: f64 },
    /// Done unless `before − after > fraction · before`.
    Decrease { fraction: f64 },
}

impl Stop {
    /// Whether a decrease from `before` to `after` ends the fit.
    pub fn done(self, before: f64, after: f64) -> bool {
        match self {
            Self::RelativeDecrease { tolerance, floor } => {
                (before - after) / before.max(floor) < tolerance
            }
            Self::Decrease { fraction } => {
                // Written so that a NaN cost (no comparison holds) ends the fit too.
                let decreased = before - after > fraction * before;
                !decreased
            }
        }
    }
}

/// A fit's rules: the damping schedule, trials per iteration, the stopping rule, iterations at
/// most.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Options {
    /// The damping `λ` of the first iteration.
    pub initial_lambda: f64,
    /// On an accepted step, `λ ← max(accept(λ), lambda_floor)`.
    pub accept: Shrink,
    pub lambda_floor: f64,
    /// On a step that does not lower the cost or cannot be evaluated, `λ ← λ · reject_factor`.
    pub reject_factor: f64,
    /// On a damped system that cannot be solved, `λ ← λ · singular_factor`.
    pub singular_factor: f64,
    /// Damped steps tried per iteration at most (solved or not).
    pub trials: usize,
    pub stop: Stop,
    /// Iterations of [`minimise`] at most.
    pub max_iterations: usize,
}

/// The log of one iteration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Iteration {
    /// The cost at the start of the iteration.
    pub cost_before: f64,
    /// The cost at its end (`cost_before` when no step was accepted).
    pub cost: f64,
    /// The damping after the iteration's updates (the next iteration starts from it).
    pub lambda: f64,
    pub accepted: bool,
    /// Euclidean norm of the accepted step, or of the last one tried when none was accepted
    /// (`None`: no damped system could be solved).
    pub step_norm: Option<f64>,
    /// Damped steps tried, solved or not.
    pub trials: usize,
    /// Whether the fit ends here ([`Stop`], or no step accepted).
    pub done: bool,
}

/// What one iteration needs of a problem, linearised at its current point.
pub trait Trials {
    /// The step at damping `lambda`, or `None` when the damped system cannot be solved.
    fn step(&mut self, lambda: f64) -> Option<Vec<f64>>;
    /// The cost of the current point moved by `step` (the problem may adjust the candidate,
    /// e.g. project it onto bounds), remembered as the candidate; `None` when it cannot be
    /// evaluated (a rejected trial).
    fn trial(&mut self, step: &[f64]) -> Option<f64>;
    /// The last candidate becomes the current point.
    fn accept(&mut self);
}

/// A problem [`minimise`] can run whole: it also linearises itself at its current point.
pub trait Problem: Trials {
    /// Forms what [`Trials::step`] needs (the Jacobian) at the current point.
    fn linearise(&mut self);
}

/// One iteration from a current point of cost `cost`, damping `lambda` (updated in place).
pub fn iterate<P: Trials + ?Sized>(
    problem: &mut P,
    cost: f64,
    lambda: &mut f64,
    opts: &Options,
) -> Iteration {
    let mut log = Iteration {
        cost_before: cost,
        cost,
        lambda: *lambda,
        accepted: false,
        step_norm: None,
        trials: 0,
        done: true,
    };
    for _ in 0..opts.trials {
        log.trials += 1;
        let Some(step) = problem.step(*lambda) else {
            *lambda *= opts.singular_factor;
            continue;
        };
        log.step_norm = Some(step.iter().map(|d| d * d).sum::<f64>().sqrt());
        match problem.trial(&step) {
            Some(c) if c < cost => {
                problem.accept();
                *lambda = opts.accept.apply(*lambda).max(opts.lambda_floor);
                log.cost = c;
                log.accepted = true;
                break;
            }
            _ => *lambda *= opts.reject_factor,
        }
    }
    log.lambda = *lambda;
    log.done = !log.accepted || opts.stop.done(cost, log.cost);
    log
}

/// A whole fit from a current point of cost `cost`: linearise and [`iterate`] until an
/// iteration is done or [`Options::max_iterations`] have run. Returns the log, one entry per
/// iteration; the problem is left at the last accepted point.
pub fn minimise<P: Problem + ?Sized>(problem: &mut P, cost: f64, opts: &Options) -> Vec<Iteration> {
    let mut lambda = opts.initial_lambda;
    let mut cost = cost;
    let mut log = Vec::new();
    for _ in 0..opts.max_iterations {
        problem.linearise();
        let it = iterate(problem, cost, &mut lambda, opts);
        cost = it.cost;
        log.push(it);
        if it.done {
            break;
        }
    }
    log
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `r = J x − y` for a fixed `J` given by columns: linear least squares.
    struct Linear {
        cols: Vec<Vec<f64>>,
        y: Vec<f64>,
        x: Vec<f64>,
        candidate: Vec<f64>,
        normal: Option<normal::Columns>,
    }

    impl Linear {
        fn residuals(&self, x: &[f64]) -> Vec<f64> {
            (0..self.y.len())
                .map(|i| {
                    self.cols
                        .iter()
                        .zip(x)
                        .map(|(c, xj)| c[i] * xj)
                        .sum::<f64>()
                        - self.y[i]
                })
                .collect()
        }
        fn cost(&self, x: &[f64]) -> f64 {
            self.residuals(x).iter().map(|r| r * r).sum()
        }
    }

    impl Trials for Linear {
        fn step(&mut self, lambda: f64) -> Option<Vec<f64>> {
            self.normal.as_ref()?.step(lambda)
        }
        fn trial(&mut self, step: &[f64]) -> Option<f64> {
            self.candidate = self.x.iter().zip(step).map(|(a, b)| a + b).collect();
            Some(self.cost(&self.candidate))
        }
        fn accept(&mut self) {
            self.x = self.candidate.clone();
        }
    }

    impl Problem for Linear {
        fn linearise(&mut self) {
            let r = self.residuals(&self.x);
            self.normal = Some(normal::Columns::new(&self.cols, &r));
        }
    }

    fn opts() -> Options {
        Options {
            initial_lambda: 1e-3,
            accept: Shrink::DividedBy(3.0),
            lambda_floor: 1e-9,
            reject_factor: 4.0,
            singular_factor: 10.0,
            trials: 8,
            stop: Stop::RelativeDecrease {
                tolerance: 1e-12,
                floor: 1e-300,
            },
            max_iterations: 50,
        }
    }

    #[test]
    fn a_linear_problem_converges_and_logs_every_iteration() {
        let mut p = Linear {
            cols: vec![vec![1.0, 0.0, 1.0], vec![0.0, 2.0, 1.0]],
            y: vec![1.0, -2.0, 0.5],
            x: vec![0.0, 0.0],
            candidate: Vec::new(),
            normal: None,
        };
        let c0 = p.cost(&p.x);
        let log = minimise(&mut p, c0, &opts());
        assert!(!log.is_empty() && log.len() < 50, "{log:?}");
        let last = log[log.len() - 1];
        assert!(last.done);
        assert!(log[0].accepted && log[0].cost < c0);
        assert_eq!(log[0].cost_before, c0);
        for w in log.windows(2) {
            assert_eq!(w[1].cost_before, w[0].cost);
            assert!(w[1].cost <= w[0].cost);
        }
        // The normal equations' solution: JᵀJ x = Jᵀy.
        let (a, b) = ([[2.0, 1.0], [1.0, 5.0]], [1.5, -3.5]);
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let x = [
            (b[0] * a[1][1] - a[0][1] * b[1]) / det,
            (a[0][0] * b[1] - a[1][0] * b[0]) / det,
        ];
        assert!(
            (p.x[0] - x[0]).abs() < 1e-6 && (p.x[1] - x[1]).abs() < 1e-6,
            "{:?}",
            p.x
        );
    }

    #[test]
    fn an_unsolvable_system_raises_the_damping_and_ends_the_fit() {
        struct Singular;
        impl Trials for Singular {
            fn step(&mut self, _: f64) -> Option<Vec<f64>> {
                None
            }
            fn trial(&mut self, _: &[f64]) -> Option<f64> {
                unreachable!("no step to try")
            }
            fn accept(&mut self) {}
        }
        let mut lambda = 1.0;
        let it = iterate(&mut Singular, 5.0, &mut lambda, &opts());
        assert_eq!(lambda, 1e8);
        assert_eq!((it.trials, it.accepted, it.done), (8, false, true));
        assert_eq!((it.cost, it.step_norm), (5.0, None));
    }

    #[test]
    fn a_candidate_that_cannot_be_evaluated_is_a_rejected_trial() {
        struct Fails(usize);
        impl Trials for Fails {
            fn step(&mut self, _: f64) -> Option<Vec<f64>> {
                Some(vec![3.0, 4.0])
            }
            fn trial(&mut self, _: &[f64]) -> Option<f64> {
                self.0 += 1;
                (self.0 == 3).then_some(1.0)
            }
            fn accept(&mut self) {}
        }
        let mut lambda = 1.0;
        let it = iterate(&mut Fails(0), 2.0, &mut lambda, &opts());
        assert_eq!(lambda, 16.0 / 3.0);
        assert_eq!((it.trials, it.accepted, it.cost), (3, true, 1.0));
        assert_eq!(it.step_norm, Some(5.0));
        // Halving the cost is no small decrease.
        assert!(!it.done);
    }

    #[test]
    fn the_stopping_rules_read_as_documented() {
        let rel = Stop::RelativeDecrease {
            tolerance: 1e-3,
            floor: 1e-12,
        };
        assert!(rel.done(1.0, 0.9999));
        assert!(!rel.done(1.0, 0.99));
        let dec = Stop::Decrease { fraction: 1e-10 };
        assert!(dec.done(1.0, 1.0));
        assert!(!dec.done(1.0, 0.5));
        assert!(dec.done(f64::NAN, 0.5));
    }
}
