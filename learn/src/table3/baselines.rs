//! The methods of Table III and their commands for the test split: the ETM (λ chosen on
//! validation), its λ ablation (λ = 0 is L_com alone), and the baselines the paper compares
//! with (RI, RI-10, RG+ETM) plus the trivial ones every table shows (zeros, the training mean,
//! nearest neighbour). A method here only maps test expressions to commands; scoring is
//! [`super::closed_loop`] and [`super::report`].

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_models::Split;
use facetwin_models::artefacts::{EtmFolder, SweepEntry};
use facetwin_models::etm::{self, FitOptions, Pairs};

use crate::etm::{EtmArgs, Targets, cfg_of};

/// What a row of the table is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Our ETM, λ chosen on the validation split.
    Ours,
    /// An ETM of the λ sweep (the ablation).
    Ablation,
    /// A baseline of the paper or a trivial one.
    Baseline,
    /// Not a method: the test samples' own commands, the floor of the closed loop.
    Reference,
}

/// One method's commands for the test split.
pub struct Method {
    pub name: String,
    pub kind: Kind,
    pub commands: Vec<Vec<f32>>,
}

/// RG+ETM's random representations: each dimension drawn from a normal distribution with the
/// training expressions' mean and standard deviation of that dimension (Box-Muller on a seeded
/// LCG), one per test sample.
pub fn random_representations(train_e: &[Vec<f32>], n: usize, seed: u64) -> Vec<Vec<f32>> {
    let d = train_e.first().map_or(0, Vec::len);
    let count = train_e.len().max(1) as f64;
    let mean: Vec<f64> = (0..d)
        .map(|j| train_e.iter().map(|e| f64::from(e[j])).sum::<f64>() / count)
        .collect();
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            (train_e
                .iter()
                .map(|e| (f64::from(e[j]) - mean[j]).powi(2))
                .sum::<f64>()
                / count)
                .sqrt()
        })
        .collect();
    let mut s = seed ^ 0x2545_F491_4F6C_DD1D;
    let mut uniform = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            (0..d)
                .map(|j| {
                    let z = (-2.0 * uniform().ln()).sqrt()
                        * (2.0 * std::f64::consts::PI * uniform()).cos();
                    (mean[j] + sd[j] * z) as f32
                })
                .collect()
        })
        .collect()
}

/// The column means of `rows`.
fn mean_row(rows: &[Vec<f32>]) -> Vec<f32> {
    let d = rows.first().map_or(0, Vec::len);
    let n = rows.len().max(1) as f64;
    (0..d)
        .map(|j| (rows.iter().map(|r| f64::from(r[j])).sum::<f64>() / n) as f32)
        .collect()
}

/// Every method's commands for the test split of `t`, and the λ sweep recorded with the ETM.
pub fn methods(
    t: &Targets,
    inv_dir: &Path,
    etm_dir: &Path,
    args: &EtmArgs,
) -> Result<(Vec<Method>, Vec<SweepEntry>)> {
    let cfg = cfg_of(t, &args.hidden, 1.0);
    let inv = etm::load(inv_dir, &cfg.inv_dims())?;
    let etm_model = etm::load(etm_dir, &cfg.etm_dims())
        .with_context(|| format!("{} (trained with other --hidden sizes?)", etm_dir.display()))?;
    let (tr_e, tr_a) = (t.rows(&t.e, Split::Train), t.rows(&t.a, Split::Train));
    let (va_e, va_a) = (
        t.rows(&t.e, Split::Validation),
        t.rows(&t.a, Split::Validation),
    );
    let (te_e, te_a) = (t.rows(&t.e, Split::Test), t.rows(&t.a, Split::Test));
    let q = t.em_rows(&te_e);
    let folder = EtmFolder::read(etm_dir)?;
    let chosen = folder.config.etm.lambda_rec;
    let mut out = vec![Method {
        name: format!("ETM (ours, λ = {chosen} chosen on validation)"),
        kind: Kind::Ours,
        commands: etm::predict(&etm_model, &q, true),
    }];
    for (s, dir) in &folder.sweep {
        let m = etm::load(dir, &cfg.etm_dims())
            .with_context(|| format!("λ sweep model {}", dir.display()))?;
        let what = if s.lambda_rec == 0.0 {
            " (L_com only)"
        } else {
            ""
        };
        out.push(Method {
            name: format!("ETM λ = {}{what}", s.lambda_rec),
            kind: Kind::Ablation,
            commands: etm::predict(&m, &q, true),
        });
    }
    let (tr_em, va_em) = (t.em_rows(&tr_e), t.em_rows(&va_e));
    let train = |opts: &FitOptions| {
        etm::train_etm_val(
            &cfg_of(t, &args.hidden, chosen),
            Pairs {
                x: &tr_em,
                y: &tr_a,
            },
            Pairs {
                x: &va_em,
                y: &va_a,
            },
            &inv,
            opts,
            |_| {},
        )
    };
    let (ri, _) = train(&FitOptions {
        epochs: 0,
        ..args.opts()
    })?;
    out.push(Method {
        name: "RI (random init)".into(),
        kind: Kind::Baseline,
        commands: etm::predict(&ri, &q, true),
    });
    let (ri10, _) = train(&FitOptions {
        epochs: 10,
        patience: 0,
        ..args.opts()
    })?;
    out.push(Method {
        name: "RI-10 (10 cycles = epochs)".into(),
        kind: Kind::Baseline,
        commands: etm::predict(&ri10, &q, true),
    });
    // The paper's RG+ETM: our ETM fed random representations instead of the test expressions.
    let rg = random_representations(&tr_e, te_e.len(), args.seed ^ 0xabc);
    out.push(Method {
        name: "RG+ETM (random e into our ETM)".into(),
        kind: Kind::Baseline,
        commands: etm::predict(&etm_model, &t.em_rows(&rg), true),
    });
    out.push(Method {
        name: "NN (command of the nearest training e)".into(),
        kind: Kind::Baseline,
        commands: etm::nearest_neighbour(&tr_e, &tr_a, &te_e),
    });
    let mean = mean_row(&tr_a);
    out.push(Method {
        name: "mean training command".into(),
        kind: Kind::Baseline,
        commands: vec![mean; te_a.len()],
    });
    out.push(Method {
        name: "zeros (every actuator at 0)".into(),
        kind: Kind::Baseline,
        commands: vec![vec![0.0; cfg.a_dims]; te_a.len()],
    });
    out.push(Method {
        name: "true command, replayed from rest (reference)".into(),
        kind: Kind::Reference,
        commands: te_a,
    });
    let sweep = folder.sweep.into_iter().map(|(s, _)| s).collect();
    Ok((out, sweep))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RG+ETM feeds random e at test time: the draws follow the training e's mean and spread,
    /// and differ from every training row (they are not a shuffle of real ones).
    #[test]
    fn rg_representations_are_random_draws_from_the_training_distribution() {
        let train: Vec<Vec<f32>> = (0..400)
            .map(|i| vec![(i % 7) as f32 * 0.1, 2.0 + (i % 5) as f32])
            .collect();
        let rg = random_representations(&train, 4000, 1);
        let mean = mean_row(&rg);
        assert!((mean[0] - 0.3).abs() < 0.02, "{mean:?}");
        assert!((mean[1] - 4.0).abs() < 0.1, "{mean:?}");
        let shuffled = rg.iter().filter(|r| train.contains(r)).count();
        assert_eq!(shuffled, 0);
        assert_eq!(rg, random_representations(&train, 4000, 1));
    }
}
