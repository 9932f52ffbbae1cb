//! What the landmarks pin down, read from the Jacobian at the solution.
//!
//! `identify` minimises `|r_data(θ)|² + |(θ - θ₀)/σ|²`: pixels of landmark error plus a weak prior
//! (one prior standard deviation `σ` costs as much as 1 px on one landmark coordinate). In units of
//! the prior, `u = (θ - θ₀)/σ`, the data's Jacobian is `J·diag(σ)`, and its singular values say how
//! many pixels (Euclidean norm over every landmark coordinate of every fit sample) a move of one
//! prior standard deviation along each direction buys:
//! - a singular value well above 1 px: the data decide that direction;
//! - one near or below 1 px: the prior does, that combination of parameters is **not** identified
//!   by the landmarks (a detector's noise of a pixel or two would hide it entirely).
//!
//! The Gauss-Newton posterior `(Jᵤᵀ Jᵤ + I)⁻¹` of that same objective gives each parameter's spread
//! after the fit as a fraction of its prior spread (`posterior_sd_ratio`): near 1, the data left it
//! where the prior put it; near 0, the data pinned it. The eigen-decomposition is a plain cyclic
//! Jacobi rotation, deterministic to the bit for the same Jacobian.

use serde::{Deserialize, Serialize};

/// A direction in parameter space the data barely see, by its largest loadings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct WeakDirection {
    /// Pixels bought by one prior standard deviation along this direction.
    pub singular_px_per_sigma: f64,
    /// The parameters that make it up (name, loading of the unit direction in prior units),
    /// largest |loading| first, those above 0.2 (at least one).
    pub loadings: Vec<(String, f64)>,
}

/// One parameter's spread after the fit, as a fraction of its prior spread.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ParameterSpread {
    pub name: String,
    pub posterior_sd_ratio: f64,
}

/// The identifiability analysis of one identification.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Identifiability {
    /// Singular values of `J·diag(σ)` (data rows only), largest first, px per prior σ.
    pub singular_px_per_sigma: Vec<f64>,
    /// How many directions buy less than [`IDENTIFIED_PX_PER_SIGMA`].
    pub unidentified: usize,
    /// The weakest directions (at most [`WEAK_SHOWN`]), weakest first.
    pub weakest: Vec<WeakDirection>,
    /// Every active parameter, in the space's order.
    pub spread: Vec<ParameterSpread>,
}

/// A direction that moves the landmarks by less than this many pixels per prior standard deviation
/// (summed in quadrature over every coordinate of every fit sample) counts as not identified.
pub const IDENTIFIED_PX_PER_SIGMA: f64 = 3.0;
/// How many weak directions a report lists.
pub const WEAK_SHOWN: usize = 6;

/// Analyses `cols` (one Jacobian column per active parameter, `data_rows` data rows first; any
/// rows after them, the prior's, are ignored), with `sigmas` the prior standard deviations and
/// `names` the parameters' names, both per column.
pub fn analyse(
    cols: &[Vec<f64>],
    data_rows: usize,
    sigmas: &[f64],
    names: &[String],
) -> Identifiability {
    let n = cols.len();
    // M = Sᵀ Jᵀ J S, over the data rows.
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let v: f64 = cols[i][..data_rows.min(cols[i].len())]
                .iter()
                .zip(&cols[j][..data_rows.min(cols[j].len())])
                .map(|(a, b)| a * b)
                .sum::<f64>()
                * sigmas[i]
                * sigmas[j];
            m[i * n + j] = v;
            m[j * n + i] = v;
        }
    }
    let (eig, vecs) = jacobi_eigen(m, n);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig[b].total_cmp(&eig[a]).then(a.cmp(&b)));
    let singular: Vec<f64> = order.iter().map(|&k| eig[k].max(0.0).sqrt()).collect();
    let unidentified = singular
        .iter()
        .filter(|&&s| s < IDENTIFIED_PX_PER_SIGMA)
        .count();
    let weakest = order
        .iter()
        .rev()
        .take(WEAK_SHOWN.min(n))
        .map(|&k| {
            let mut l: Vec<(usize, f64)> = (0..n).map(|i| (i, vecs[i * n + k])).collect();
            // A direction's sign is arbitrary: make its largest loading positive.
            l.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()).then(a.0.cmp(&b.0)));
            let sign = if l.first().is_some_and(|x| x.1 < 0.0) {
                -1.0
            } else {
                1.0
            };
            let loadings: Vec<(String, f64)> = l
                .iter()
                .enumerate()
                .take_while(|(r, x)| *r == 0 || x.1.abs() > 0.2)
                .map(|(_, &(i, v))| (names.get(i).cloned().unwrap_or_default(), sign * v))
                .collect();
            WeakDirection {
                singular_px_per_sigma: eig[k].max(0.0).sqrt(),
                loadings,
            }
        })
        .collect();
    // Posterior covariance in prior units: V diag(1/(λ+1)) Vᵀ; its diagonal's square root.
    let spread = (0..n)
        .map(|i| {
            let var: f64 = (0..n)
                .map(|k| vecs[i * n + k] * vecs[i * n + k] / (eig[k].max(0.0) + 1.0))
                .sum();
            ParameterSpread {
                name: names.get(i).cloned().unwrap_or_default(),
                posterior_sd_ratio: var.sqrt(),
            }
        })
        .collect();
    Identifiability {
        singular_px_per_sigma: singular,
        unidentified,
        weakest,
        spread,
    }
}

/// Eigenvalues and eigenvectors (column `k` of the row-major `n×n` result) of a symmetric matrix by
/// cyclic Jacobi rotations.
fn jacobi_eigen(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let scale: f64 = a
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum::<f64>()
            .sqrt();
        if off <= 1e-15 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let akp = a[k * n + p];
                    let akq = a[k * n + q];
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let apk = a[p * n + k];
                    let aqk = a[q * n + k];
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

/// The report's section: the spectrum, the weakest directions, and the parameters the data did not
/// pin (posterior spread above half the prior's), grouped.
pub fn report_md(id: &Identifiability) -> String {
    let mut md = String::from("## What the landmarks pin down\n\n");
    let s = &id.singular_px_per_sigma;
    let pick = |q: f64| s[((s.len() as f64 - 1.0) * q).round() as usize];
    if s.is_empty() {
        md.push_str("No active parameters.\n");
        return md;
    }
    md.push_str(&format!(
        "Singular values of the landmark Jacobian of the last iteration (at the fitted parameters, or one step before), in px per prior standard deviation \
         (one σ costs as much as 1 px on one coordinate): largest {:.1}, median {:.2}, smallest {:.3}. \
         **{} of {} directions buy less than {IDENTIFIED_PX_PER_SIGMA} px** per σ: there the weak prior \
         decides, not the data.\n\n",
        s[0],
        pick(0.5),
        s[s.len() - 1],
        id.unidentified,
        s.len()
    ));
    md.push_str("| weakest direction | px per σ | made of (loading) |\n|---|---|---|\n");
    for (k, w) in id.weakest.iter().enumerate() {
        md.push_str(&format!(
            "| {} | {:.3} | {} |\n",
            k + 1,
            w.singular_px_per_sigma,
            w.loadings
                .iter()
                .map(|(n, l)| format!("{n} {l:+.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let loose: Vec<&ParameterSpread> = id
        .spread
        .iter()
        .filter(|p| p.posterior_sd_ratio > 0.5)
        .collect();
    md.push_str(&format!(
        "\n{} of {} parameters keep more than half their prior spread after the fit (not pinned by the \
         landmarks){}\n",
        loose.len(),
        id.spread.len(),
        if loose.is_empty() {
            ".".to_string()
        } else {
            format!(
                ": {}.",
                loose
                    .iter()
                    .map(|p| format!("{} ({:.2})", p.name, p.posterior_sd_ratio))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    ));
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("p{i}")).collect()
    }

    #[test]
    fn a_parameter_the_data_never_see_is_named_and_keeps_its_prior() {
        // p0 moves the residuals strongly, p1 not at all, p2 only together with p3 (p2 - p3 is
        // invisible).
        let rows = 40;
        let c0: Vec<f64> = (0..rows).map(|r| (r as f64 * 0.37).sin() * 5.0).collect();
        let c1 = vec![0.0; rows];
        let c2: Vec<f64> = (0..rows).map(|r| (r as f64 * 0.11).cos() * 4.0).collect();
        let c3 = c2.clone();
        let id = analyse(&[c0, c1, c2, c3], rows, &[1.0; 4], &names(4));
        assert_eq!(id.singular_px_per_sigma.len(), 4);
        assert_eq!(id.unidentified, 2, "{:?}", id.singular_px_per_sigma);
        assert!(id.singular_px_per_sigma[0] > 10.0);
        // The two null directions: p1 alone, and p2 - p3.
        let null_names: Vec<Vec<&str>> = id.weakest[..2]
            .iter()
            .map(|w| {
                let mut v: Vec<&str> = w.loadings.iter().map(|(n, _)| n.as_str()).collect();
                v.sort();
                v
            })
            .collect();
        assert!(null_names.contains(&vec!["p1"]), "{null_names:?}");
        assert!(null_names.contains(&vec!["p2", "p3"]), "{null_names:?}");
        let pair = id.weakest[..2]
            .iter()
            .find(|w| w.loadings.len() == 2)
            .expect("the p2 - p3 direction");
        assert!(pair.loadings[0].1 * pair.loadings[1].1 < 0.0, "{pair:?}");
        assert!((id.spread[1].posterior_sd_ratio - 1.0).abs() < 1e-9);
        assert!(id.spread[0].posterior_sd_ratio < 0.05);
        let md = report_md(&id);
        assert!(md.contains("**2 of 4 directions"), "{md}");
        assert!(md.contains("p1 (1.00)"), "{md}");
    }

    #[test]
    fn the_prior_scale_enters_and_prior_rows_are_ignored() {
        let rows = 10;
        let c: Vec<f64> = (0..rows).map(|r| 1.0 + r as f64).collect();
        let mut with_prior = c.clone();
        with_prior.push(1e6);
        let small = analyse(std::slice::from_ref(&c), rows, &[0.01], &names(1));
        let large = analyse(&[with_prior], rows, &[100.0], &names(1));
        let norm = c.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((small.singular_px_per_sigma[0] - 0.01 * norm).abs() < 1e-9);
        assert!((large.singular_px_per_sigma[0] - 100.0 * norm).abs() < 1e-6);
        assert_eq!(small.unidentified, 1);
        assert_eq!(large.unidentified, 0);
    }

    #[test]
    fn jacobi_reproduces_a_known_spectrum() {
        // Rotate diag(9, 4, 1) by a fixed orthonormal basis.
        let q = [[0.6, 0.8, 0.0], [-0.8, 0.6, 0.0], [0.0, 0.0, 1.0]];
        let d = [9.0, 4.0, 1.0];
        let mut a = vec![0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                a[i * 3 + j] = (0..3).map(|k| q[i][k] * d[k] * q[j][k]).sum();
            }
        }
        let (mut e, _) = jacobi_eigen(a, 3);
        e.sort_by(|a, b| b.total_cmp(a));
        for (x, y) in e.iter().zip(d) {
            assert!((x - y).abs() < 1e-12, "{e:?}");
        }
    }
}
