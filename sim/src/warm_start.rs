//! Warm starts for quasi-static settling: a predicted equilibrium to step from.
//!
//! The skin rests on an elastic foundation, so every command has one equilibrium and the face
//! reached does not depend on where the settle starts. Where it starts only decides how many steps
//! it takes. A plain loop steps from the pose before (or from neutral); [`EquilibriumPredictor`]
//! instead guesses the equilibrium of a command from a few hundred settled examples and
//! [`FaceSim::warm_start`] puts the model there, at rest, before the settle. The settle itself is
//! unchanged (same physics, same convergence criterion), so the face it converges to is the same
//! within the criterion; `sim/tests/warm_start.rs` measures that against settling from neutral.
//!
//! The quasi-static response is close to linear in the command: the predictor is a least-squares
//! fit of every DOF position on the varied commands, their squares, their products with the jaw
//! (the one large rotation) and the products of the brow actuators (their pads pull the same
//! forehead skin, which buckles under hard pulls), fitted on settles from the neutral face at a
//! tolerance ten times tighter than the one it serves. Measured on the default face (`cargo run
//! --release -p facetwin-sim --example bench_settle -- mjcf/generated/pengrui.xml 150`, 12 mm
//! brows), with plain steps: 16.7 steps on average from the neutral face, 15.7 from the previous
//! pose, 9.7 from the prediction (10.5 without the brow products; with 6 mm brows it was 9.0, 8.2
//! and 4.8); with the default Anderson-accelerated settle 11.3, 11.0 and 6.8.
//!
//! It is a pure function of the model and the fitting seed, so a dataset made with it is as
//! deterministic as one without. It is not a physical model: it never replaces the settle.

use std::path::Path;

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, actuator_by_name, neutral_command};
use nalgebra::{DMatrix, DVector};

use crate::error::SimError;
use crate::face_sim::{FaceSim, SettleOptions};

/// Settles commands `part.0`, `part.0 + part.1`, ... of `commands` on `sim`, each from its settled
/// neutral face, at a tolerance ten times tighter than `opts`; `None` where a settle did not
/// converge. Leaves `sim` in the settled neutral state.
fn settle_each(
    sim: &mut FaceSim,
    commands: &[[f64; ACTUATOR_COUNT]],
    part: (usize, usize),
    opts: &SettleOptions,
) -> Result<Vec<Option<Vec<f64>>>, SimError> {
    let tight = SettleOptions {
        max_steps: opts.max_steps.max(400),
        disp_tol_m: opts.disp_tol_m / 10.0,
        ..*opts
    };
    sim.reset();
    sim.settle(&tight)?;
    let neutral = sim.save_state();
    let mut out = Vec::new();
    for a in commands.iter().skip(part.0).step_by(part.1.max(1)) {
        sim.defer_forward(); // the settle's first step recomputes what restoring would
        sim.restore_state(&neutral)?;
        sim.set_command(a)?;
        let r = sim.settle(&tight)?;
        out.push(r.settled.then(|| sim.positions().to_vec()));
    }
    sim.restore_state(&neutral)?;
    Ok(out)
}

const MAGIC: &[u8; 8] = b"FTEQPR02";

/// Every pair of brow actuators among `varied`, as indices into it.
fn brow_pairs(varied: &[usize]) -> Vec<(usize, usize)> {
    let brow: Vec<usize> = (0..varied.len())
        .filter(|&k| {
            facetwin_mjcf::ACTUATORS
                .get(varied[k])
                .is_some_and(|a| a.region == facetwin_mjcf::actuators::Region::Brows)
        })
        .collect();
    brow.iter()
        .enumerate()
        .flat_map(|(i, &k)| brow[i + 1..].iter().map(move |&l| (k, l)))
        .collect()
}

/// Predicts the settled DOF positions of a command (see the module docs).
#[derive(Clone, Debug)]
pub struct EquilibriumPredictor {
    /// Actuators whose commands the prediction depends on (the others stay at neutral).
    varied: Vec<usize>,
    /// Index into `varied` of the jaw, whose products with the others are features.
    jaw: Option<usize>,
    /// Pairs of indices into `varied` of brow actuators, whose products are features: brow pads
    /// pull the same forehead skin, which buckles when they pull hard, so their effects do not add.
    brow_pairs: Vec<(usize, usize)>,
    /// `features × dofs`, row-major.
    weights: Vec<f64>,
    nq: usize,
}

impl EquilibriumPredictor {
    /// Fits the predictor on `samples` random commands of the `varied` actuators (uniform in
    /// [0, 1], drawn from `seed`), each settled from the model's settled neutral face. Leaves the
    /// simulation in the settled neutral state.
    pub fn fit(
        sim: &mut FaceSim,
        varied: &[usize],
        samples: usize,
        seed: u64,
        opts: &SettleOptions,
    ) -> Result<Self, SimError> {
        let p = Self::unfitted(varied);
        let commands = p.commands(samples, seed)?;
        let settled = settle_each(sim, &commands, (0, 1), opts)?;
        p.solve(&commands, settled)
    }

    /// [`EquilibriumPredictor::fit`] with its settles shared among `threads` simulations of the
    /// model `xml`, each loaded in its own thread. Every settle starts from the settled neutral
    /// face, so the predictor is the same, bit for bit, whatever the number of threads
    /// (`sim/tests/warm_start.rs` checks it).
    pub fn fit_parallel(
        xml: &Path,
        threads: usize,
        varied: &[usize],
        samples: usize,
        seed: u64,
        opts: &SettleOptions,
    ) -> Result<Self, SimError> {
        let p = Self::unfitted(varied);
        let commands = p.commands(samples, seed)?;
        let threads = threads.clamp(1, samples.max(1));
        let parts: Vec<Result<Vec<Option<Vec<f64>>>, SimError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let commands = &commands;
                    scope.spawn(move || {
                        let mut sim = FaceSim::load(xml)?;
                        settle_each(&mut sim, commands, (t, threads), opts)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(SimError::WarmStart {
                            message: "a fitting thread panicked".into(),
                        })
                    })
                })
                .collect()
        });
        let parts = parts.into_iter().collect::<Result<Vec<_>, _>>()?;
        // Thread t settled commands t, t + threads, ...: put them back in order.
        let mut settled = vec![None; commands.len()];
        for (t, part) in parts.into_iter().enumerate() {
            for (k, q) in part.into_iter().enumerate() {
                settled[t + k * threads] = q;
            }
        }
        p.solve(&commands, settled)
    }

    fn unfitted(varied: &[usize]) -> Self {
        let jaw = actuator_by_name("jaw_open")
            .and_then(|spec| varied.iter().position(|&i| i == spec.index));
        EquilibriumPredictor {
            varied: varied.to_vec(),
            jaw,
            brow_pairs: brow_pairs(varied),
            weights: Vec::new(),
            nq: 0,
        }
    }

    /// The fitting commands: `samples` draws of the varied actuators from `seed`.
    fn commands(&self, samples: usize, seed: u64) -> Result<Vec<[f64; ACTUATOR_COUNT]>, SimError> {
        let nf = self.feature_count();
        if samples < nf {
            return Err(SimError::WarmStart {
                message: format!("{samples} samples cannot fit {nf} features"),
            });
        }
        let mut rng = SplitMix64(seed);
        Ok((0..samples)
            .map(|_| {
                let mut a = neutral_command();
                for &i in &self.varied {
                    a[i] = rng.unit();
                }
                a
            })
            .collect())
    }

    /// Least squares of the settled positions (`None`: not settled, left out) on the features.
    fn solve(
        mut self,
        commands: &[[f64; ACTUATOR_COUNT]],
        settled: Vec<Option<Vec<f64>>>,
    ) -> Result<Self, SimError> {
        let nf = self.feature_count();
        let mut features = Vec::with_capacity(commands.len() * nf);
        let mut targets = Vec::new();
        let mut nq = 0;
        for (a, q) in commands.iter().zip(settled) {
            if let Some(q) = q {
                features.extend(self.features(a));
                nq = q.len();
                targets.extend(q);
            }
        }
        let rows = features.len() / nf;
        if rows < nf {
            return Err(SimError::WarmStart {
                message: format!("only {rows} of {} fitting settles settled", commands.len()),
            });
        }
        let f = DMatrix::from_row_slice(rows, nf, &features);
        let q = DMatrix::from_row_slice(rows, nq, &targets);
        // Ridge-regularised normal equations: the features are well scaled (all in [0, 1]).
        let mut normal = f.transpose() * &f;
        for k in 0..nf {
            normal[(k, k)] += 1e-8 * rows as f64;
        }
        let chol = normal.cholesky().ok_or_else(|| SimError::WarmStart {
            message: "the fitting problem is singular".into(),
        })?;
        let w = chol.solve(&(f.transpose() * q));
        self.weights = (0..nf)
            .flat_map(|r| w.row(r).iter().copied().collect::<Vec<_>>())
            .collect();
        self.nq = nq;
        Ok(self)
    }

    fn feature_count(&self) -> usize {
        let n = self.varied.len();
        2 * n + 1 + if self.jaw.is_some() { n - 1 } else { 0 } + self.brow_pairs.len()
    }

    fn features(&self, a: &[f64; ACTUATOR_COUNT]) -> Vec<f64> {
        let x: Vec<f64> = self.varied.iter().map(|&i| a[i]).collect();
        let mut f = Vec::with_capacity(self.feature_count());
        f.extend_from_slice(&x);
        f.push(1.0);
        f.extend(x.iter().map(|v| v * v));
        if let Some(j) = self.jaw {
            f.extend(
                x.iter()
                    .enumerate()
                    .filter(|(k, _)| *k != j)
                    .map(|(_, v)| v * x[j]),
            );
        }
        f.extend(self.brow_pairs.iter().map(|&(k, l)| x[k] * x[l]));
        f
    }

    /// The predictor as bytes (little-endian; see [`EquilibriumPredictor::from_bytes`]), to cache
    /// it beside the model it was fitted on.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(16 + 8 * (self.varied.len() + self.weights.len()));
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(self.varied.len() as u64).to_le_bytes());
        out.extend_from_slice(&(self.nq as u64).to_le_bytes());
        for &i in &self.varied {
            out.extend_from_slice(&(i as u64).to_le_bytes());
        }
        for w in &self.weights {
            out.extend_from_slice(&w.to_le_bytes());
        }
        out
    }

    /// Reads bytes written by [`EquilibriumPredictor::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SimError> {
        let bad = |m: &str| SimError::WarmStart {
            message: format!("cached predictor: {m}"),
        };
        let rest = bytes
            .strip_prefix(MAGIC)
            .ok_or_else(|| bad("not a predictor file"))?;
        let mut words = rest.chunks_exact(8).map(|c| {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            b
        });
        let mut next_u64 = || {
            words
                .next()
                .map(u64::from_le_bytes)
                .ok_or_else(|| bad("truncated"))
        };
        let nv = next_u64()? as usize;
        let nq = next_u64()? as usize;
        if nv > ACTUATOR_COUNT {
            return Err(bad("more varied actuators than the robot has"));
        }
        let varied = (0..nv)
            .map(|_| next_u64().map(|i| i as usize))
            .collect::<Result<Vec<_>, _>>()?;
        if varied.iter().any(|&i| i >= ACTUATOR_COUNT) {
            return Err(bad("actuator index out of range"));
        }
        let jaw = actuator_by_name("jaw_open")
            .and_then(|spec| varied.iter().position(|&i| i == spec.index));
        let mut p = EquilibriumPredictor {
            brow_pairs: brow_pairs(&varied),
            varied,
            jaw,
            weights: Vec::new(),
            nq,
        };
        let n = p.feature_count() * nq;
        p.weights = (0..n)
            .map(|_| next_u64().map(f64::from_bits))
            .collect::<Result<Vec<_>, _>>()?;
        if next_u64().is_ok() {
            return Err(bad("trailing bytes"));
        }
        Ok(p)
    }

    /// Whether a command differs from neutral only in the actuators this predictor was fitted on.
    pub fn covers(&self, a: &[f64; ACTUATOR_COUNT]) -> bool {
        let neutral = neutral_command();
        (0..ACTUATOR_COUNT).all(|i| self.varied.contains(&i) || a[i] == neutral[i])
    }

    /// The predicted DOF positions of a command.
    pub fn predict(&self, a: &[f64; ACTUATOR_COUNT]) -> DVector<f64> {
        let f = self.features(a);
        let mut q = DVector::zeros(self.nq);
        for (r, fr) in f.iter().enumerate() {
            let row = &self.weights[r * self.nq..(r + 1) * self.nq];
            for (qi, w) in q.iter_mut().zip(row) {
                *qi += fr * w;
            }
        }
        q
    }
}

impl FaceSim {
    /// Puts the model at rest at the predicted equilibrium of the current command, so that the
    /// next settle starts there. Does nothing (and returns `false`) when the command moves an
    /// actuator the predictor was not fitted on, or the predictor belongs to another model.
    pub fn warm_start(&mut self, predictor: &EquilibriumPredictor) -> Result<bool, SimError> {
        let a = *self.command();
        if !predictor.covers(&a) || predictor.nq != self.positions().len() {
            return Ok(false);
        }
        let q = predictor.predict(&a);
        self.set_positions_at_rest(q.as_slice())?;
        Ok(true)
    }
}

/// A small deterministic generator for the fitting commands (no dependency on `rand`'s stream
/// stability across versions).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}
