//! How much the imitation moves when everything is retrained from another seed: each seed's
//! own pipeline (its EDM, the ETM-INV trained on that EDM's reading of the twin, its ETM, and the
//! λ, refinement and gain chosen for it on the validation prototypes) imitates the test
//! prototypes, judged by the pipeline's own EDM and from outside by the FER-2013 judge.
//!
//! What it is for: the spread across retrainings that a single run hides (two earlier reruns of
//! the same command differed by 30 points of self-judged accuracy). What it is not: a choice.
//! The test prototypes choose nothing here; `experiment paper` has chosen its EDM on validation
//! before this runs, and the table only reports.

use std::path::Path;

use serde::Serialize;

use crate::error::{Context, Result};
use crate::eval_imitation::OursScore;
use crate::transfer::MappingOverride;

/// One retrained pipeline to score.
pub struct Retrained<'a> {
    pub seed: u64,
    pub edm: &'a Path,
    pub etm: &'a Path,
    pub mapping: MappingOverride,
}

/// One pipeline's test figures.
#[derive(Clone, Debug, Serialize)]
pub struct RetrainedScore {
    pub seed: u64,
    pub refine_steps: Option<usize>,
    pub expression_gain: Option<f64>,
    /// The pipeline's own EDM, nearest centroid over `e`.
    pub accuracy: f64,
    /// The FER-2013 judge on the imitations.
    pub fer_accuracy: f64,
    /// The judge on the human inputs (its ceiling on these faces).
    pub fer_ceiling: f64,
    pub expression_mse_vs_human_reading: f64,
    pub expression_cosine_vs_human_reading: f64,
    /// The same run's other rows: the unrefined ETM and the trivial baselines.
    pub others: Vec<crate::eval_imitation::MethodScore>,
}

/// Mean, sample standard deviation, and range of one figure across the retrainings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// Of `xs` (sd 0 for one value, NaN for none).
    pub fn of(xs: &[f64]) -> Self {
        let (mean, sd) = if xs.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            crate::experiment::cell::mean_sd(xs)
        };
        Spread {
            mean,
            sd,
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// `eval imitation` of every pipeline on `protos_test` (into `out/seed-<s>/`), then
/// `out/retrainings.md` and `.json`: each seed's figures and their spread.
pub fn run(
    pipelines: &[Retrained],
    protos_test: &Path,
    xml: &Path,
    out: &Path,
) -> Result<Vec<RetrainedScore>> {
    let mut scores = Vec::new();
    for p in pipelines {
        let dir = out.join(format!("seed-{}", p.seed));
        let mut twin = facetwin_sim::FaceSim::load(xml)?;
        let s: OursScore = crate::eval_imitation::run(
            protos_test,
            p.edm,
            p.etm,
            None,
            p.mapping,
            &mut twin,
            &dir,
        )?;
        scores.push(RetrainedScore {
            seed: p.seed,
            refine_steps: p.mapping.refine_steps,
            expression_gain: p.mapping.expression_gain,
            accuracy: s.accuracy,
            fer_accuracy: s.fer_accuracy,
            fer_ceiling: s.fer_ceiling,
            expression_mse_vs_human_reading: s.expression_mse_vs_human_reading,
            expression_cosine_vs_human_reading: s.expression_cosine_vs_human_reading,
            others: s.others,
        });
    }
    write(&scores, protos_test, out)?;
    Ok(scores)
}

/// The folder's own name: the report reads the same wherever the run's folder is.
fn folder_name(dir: &Path) -> String {
    dir.file_name().map_or_else(
        || dir.display().to_string(),
        |d| d.to_string_lossy().into_owned(),
    )
}

fn write(scores: &[RetrainedScore], protos_test: &Path, out: &Path) -> Result<()> {
    let col = |f: fn(&RetrainedScore) -> f64| Spread::of(&scores.iter().map(f).collect::<Vec<_>>());
    let spreads = [
        ("own EDM's accuracy", col(|s| s.accuracy), true),
        ("FER judge's accuracy", col(|s| s.fer_accuracy), true),
        (
            "FER judge on the human inputs (ceiling)",
            col(|s| s.fer_ceiling),
            true,
        ),
        (
            "e MSE vs the human's reading",
            col(|s| s.expression_mse_vs_human_reading),
            false,
        ),
        (
            "e cosine vs the human's reading",
            col(|s| s.expression_cosine_vs_human_reading),
            false,
        ),
    ];
    let mut md = format!(
        "# The imitation across retrainings ({} seeds, test prototypes `{}`)\n\nEach seed's whole pipeline (its EDM, the ETM-INV on that EDM's reading of the twin, its ETM, and the λ, refinement and gain chosen for it on the validation prototypes) on the test prototypes. Reported only: nothing was chosen on these faces.\n\n| seed | steps, gain | own EDM's accuracy | FER judge's accuracy | FER on the humans (ceiling) | e MSE | e cosine |\n|---|---|---|---|---|---|---|\n",
        scores.len(),
        folder_name(protos_test)
    );
    let opt = |v: Option<String>| v.unwrap_or_else(|| "folder's".into());
    for s in scores {
        md.push_str(&format!(
            "| {} | {}, {} | {:.1} % | {:.1} % | {:.1} % | {:.4} | {:.3} |\n",
            s.seed,
            opt(s.refine_steps.map(|v| v.to_string())),
            opt(s.expression_gain.map(|v| v.to_string())),
            100.0 * s.accuracy,
            100.0 * s.fer_accuracy,
            100.0 * s.fer_ceiling,
            s.expression_mse_vs_human_reading,
            s.expression_cosine_vs_human_reading
        ));
    }
    md.push_str("\n| figure | mean | sd across seeds | range |\n|---|---|---|---|\n");
    for (name, sp, percent) in &spreads {
        let f = |x: f64| {
            if *percent {
                format!("{:.1} %", 100.0 * x)
            } else {
                format!("{x:.4}")
            }
        };
        md.push_str(&format!(
            "| {name} | {} | {} | {} – {} |\n",
            f(sp.mean),
            f(sp.sd),
            f(sp.min),
            f(sp.max)
        ));
    }
    md.push_str(&others_table(scores));
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    std::fs::write(out.join("retrainings.md"), &md)
        .with_context(|| format!("cannot write {}", out.join("retrainings.md").display()))?;
    let json = serde_json::json!({
        "test_prototypes": folder_name(protos_test),
        "seeds": scores,
        "spread": spreads.iter().map(|(name, sp, _)| serde_json::json!({"figure": name, "spread": sp})).collect::<Vec<_>>(),
    });
    std::fs::write(
        out.join("retrainings.json"),
        serde_json::to_string_pretty(&json)?,
    )
    .with_context(|| format!("cannot write {}", out.join("retrainings.json").display()))?;
    print!("{md}");
    Ok(())
}

/// The runs' other rows (the unrefined ETM, the trivial baselines) beside ours, each as its
/// mean ± sd over the seeds whose run had a row of that name, in the order they first appear.
fn others_table(scores: &[RetrainedScore]) -> String {
    use crate::eval_imitation::MethodScore;
    // Ours as a row like the others, so every row is summarised the same way.
    let rows: Vec<MethodScore> = scores
        .iter()
        .flat_map(|s| {
            let ours = MethodScore {
                method: "ours".into(),
                accuracy: s.accuracy,
                expression_mse_vs_human_reading: s.expression_mse_vs_human_reading,
                fer_accuracy: s.fer_accuracy,
            };
            std::iter::once(ours).chain(s.others.iter().cloned())
        })
        .collect();
    let mut names: Vec<&str> = Vec::new();
    for r in &rows {
        if !names.contains(&r.method.as_str()) {
            names.push(&r.method);
        }
    }
    let mut t = String::from(
        "\nOurs beside the same runs' other rows (mean ± sd over the seeds that have the row):\n\n| method | seeds | own EDM's accuracy | FER judge's accuracy | e MSE |\n|---|---|---|---|---|\n",
    );
    for name in names {
        let of: Vec<&MethodScore> = rows.iter().filter(|r| r.method == name).collect();
        let col =
            |f: fn(&MethodScore) -> f64| Spread::of(&of.iter().map(|r| f(r)).collect::<Vec<_>>());
        let (acc, fer, mse) = (
            col(|r| r.accuracy),
            col(|r| r.fer_accuracy),
            col(|r| r.expression_mse_vs_human_reading),
        );
        t.push_str(&format!(
            "| {name} | {} | {:.1} ± {:.1} % | {:.1} ± {:.1} % | {:.4} ± {:.4} |\n",
            of.len(),
            100.0 * acc.mean,
            100.0 * acc.sd,
            100.0 * fer.mean,
            100.0 * fer.sd,
            mse.mean,
            mse.sd
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::{RetrainedScore, Spread, others_table};
    use crate::eval_imitation::MethodScore;

    fn row(method: &str, accuracy: f64) -> MethodScore {
        MethodScore {
            method: method.into(),
            accuracy,
            expression_mse_vs_human_reading: 0.01,
            fer_accuracy: 0.14,
        }
    }

    fn seed(seed: u64, accuracy: f64, others: Vec<MethodScore>) -> RetrainedScore {
        RetrainedScore {
            seed,
            refine_steps: Some(25),
            expression_gain: Some(2.0),
            accuracy,
            fer_accuracy: 0.3,
            fer_ceiling: 0.4,
            expression_mse_vs_human_reading: 0.01,
            expression_cosine_vs_human_reading: 0.7,
            others,
        }
    }

    #[test]
    fn the_baselines_sit_beside_ours_averaged_over_the_seeds_that_have_them() {
        let t = others_table(&[
            seed(
                0,
                0.6,
                vec![
                    row("RG (random commands)", 0.1),
                    row("twin at neutral", 0.14),
                ],
            ),
            seed(1, 0.8, vec![row("RG (random commands)", 0.2)]),
        ]);
        let lines: Vec<&str> = t.lines().filter(|l| l.starts_with("| ")).collect();
        assert_eq!(
            lines[1],
            "| ours | 2 | 70.0 ± 14.1 % | 30.0 ± 0.0 % | 0.0100 ± 0.0000 |"
        );
        assert!(
            lines[2].starts_with("| RG (random commands) | 2 | 15.0 ± 7.1 % |"),
            "{t}"
        );
        assert!(
            lines[3].starts_with("| twin at neutral | 1 | 14.0 ± 0.0 % |"),
            "{t}"
        );
    }

    #[test]
    fn the_spread_is_the_sample_sd_and_the_range() {
        let s = Spread::of(&[0.2, 0.4, 0.6]);
        assert!((s.mean - 0.4).abs() < 1e-12);
        assert!((s.sd - 0.2).abs() < 1e-12);
        assert_eq!((s.min, s.max), (0.2, 0.6));
        assert_eq!(Spread::of(&[0.3]).sd, 0.0);
        assert!(Spread::of(&[]).sd.is_nan());
    }
}
