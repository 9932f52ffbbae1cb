//! Choosing, on validation prototypes, how an ETM folder maps a human's reading to a command:
//! the refinement's step count and the expression gain ([`crate::transfer`]).
//!
//! Every candidate `(steps, gain)` runs `eval imitation` on the validation prototypes (faces of
//! morphologies no model trained on, and not the test prototypes: test data chooses nothing);
//! the one with the highest accuracy wins, ties going to the lower expression error against the
//! human's reading, then to fewer steps, then to the smaller gain. `experiment paper` runs it
//! for each candidate EDM's chosen ETM, and `facetwin eval choose-mapping` for any ETM folder
//! (`--write` then records the choice in the folder's `refine.json`, which `imitate` and
//! `eval imitation` follow).

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_models::refine::RefineOptions;
use serde::{Deserialize, Serialize};

use crate::transfer::{MappingOverride, check_gain};

/// `eval imitation` of `etm` under `mapping` on the validation prototypes, into `dir`: our
/// row's accuracy and its expression error against the human's reading.
pub fn validation_score(
    protos_val: &Path,
    edm: &Path,
    etm: &Path,
    mapping: MappingOverride,
    twin: &mut facetwin_sim::FaceSim,
    dir: &Path,
) -> Result<(f64, f64)> {
    let ours = crate::eval_imitation::run(protos_val, edm, etm, None, mapping, twin, dir)?;
    Ok((ours.accuracy, ours.expression_mse_vs_human_reading))
}

/// The position of the best of `(accuracy, expression error)` validation scores: the highest
/// accuracy, then the lower error, then the first. Every choice on validation data is made by
/// it.
pub fn best_by_validation(scores: impl IntoIterator<Item = (f64, f64)>) -> Option<usize> {
    scores
        .into_iter()
        .enumerate()
        .max_by(|(i, a), (j, b)| a.0.total_cmp(&b.0).then(b.1.total_cmp(&a.1)).then(j.cmp(i)))
        .map(|(i, _)| i)
}

/// Writes a choice's record as `dir/choice.json`.
pub fn write_choice(dir: &Path, json: &serde_json::Value) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(dir.join("choice.json"), serde_json::to_string_pretty(json)?)
        .with_context(|| format!("cannot write {}", dir.display()))
}

/// The chosen mapping of a `choice.json` and its validation figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MappingChoice {
    pub steps: usize,
    pub expression_gain: f64,
    pub accuracy: f64,
    pub error: f64,
}

/// One candidate's row of a mapping's `choice.json`.
#[derive(Debug, Serialize, Deserialize)]
struct CandidateRow {
    steps: usize,
    /// Absent in a file written before gains were chosen: 1.
    #[serde(default = "unit_gain")]
    expression_gain: f64,
    accuracy: f64,
    expression_mse_vs_human_reading: f64,
}

/// A mapping's `choice.json` ([`choose_mapping`] writes it, [`read_mapping_choice`] reads it);
/// written through a [`serde_json::Value`], so its keys are sorted.
#[derive(Debug, Serialize, Deserialize)]
struct MappingChoiceFile {
    chosen_steps: usize,
    /// Absent in a file written before gains were chosen: 1.
    #[serde(default = "unit_gain")]
    chosen_gain: f64,
    #[serde(default)]
    etm: String,
    #[serde(default)]
    validation_prototypes: String,
    #[serde(default)]
    criterion: String,
    #[serde(default)]
    validation: Vec<CandidateRow>,
}

fn unit_gain() -> f64 {
    1.0
}

/// The candidates in the order ties are broken in: fewer steps first, then smaller gains.
fn grid(steps: &[usize], gains: &[f64]) -> Result<Vec<(usize, f64)>> {
    let mut steps = steps.to_vec();
    steps.sort_unstable();
    steps.dedup();
    let mut gains = gains.to_vec();
    for g in &gains {
        check_gain(*g, "choose-mapping")?;
    }
    gains.sort_by(f64::total_cmp);
    gains.dedup();
    crate::error::ensure!(
        !steps.is_empty() && !gains.is_empty(),
        "choose-mapping: no candidate (give at least one step count and one gain)"
    );
    Ok(steps
        .iter()
        .flat_map(|s| gains.iter().map(move |g| (*s, *g)))
        .collect())
}

/// Runs `eval imitation` on the validation prototypes for `etm` at every `(steps, gain)` of the
/// grid (into `dir/steps-<n>_gain-<g>/`) and writes `dir/choice.json`: every candidate's
/// accuracy and expression error, and the chosen one (module docs).
pub fn choose_mapping(
    steps: &[usize],
    gains: &[f64],
    etm: &Path,
    protos_val: &Path,
    edm: &Path,
    dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<MappingChoice> {
    let mut scored = Vec::new();
    for (n, g) in grid(steps, gains)? {
        let mapping = MappingOverride {
            refine_steps: Some(n),
            expression_gain: Some(g),
        };
        let sub = dir.join(format!("steps-{n}_gain-{g}"));
        let (acc, err) = validation_score(protos_val, edm, etm, mapping, twin, &sub)?;
        eprintln!(
            "[choose-mapping] {n} steps, gain {g}: {:.1} % (e MSE {err:.4})",
            100.0 * acc
        );
        scored.push(MappingChoice {
            steps: n,
            expression_gain: g,
            accuracy: acc,
            error: err,
        });
    }
    let best = best_by_validation(scored.iter().map(|s| (s.accuracy, s.error)))
        .map(|i| scored[i])
        .context("no candidate mapping")?;
    let file = MappingChoiceFile {
        chosen_steps: best.steps,
        chosen_gain: best.expression_gain,
        etm: etm.display().to_string(),
        validation_prototypes: protos_val.display().to_string(),
        criterion: "imitation accuracy on the validation prototypes (ties: lower e error vs the human's reading, then fewer steps, then the smaller gain)".into(),
        validation: scored
            .iter()
            .map(|s| CandidateRow {
                steps: s.steps,
                expression_gain: s.expression_gain,
                accuracy: s.accuracy,
                expression_mse_vs_human_reading: s.error,
            })
            .collect(),
    };
    write_choice(dir, &serde_json::to_value(&file)?)?;
    Ok(best)
}

/// The chosen mapping of `dir/choice.json` (one written before gains were chosen: gain 1).
pub fn read_mapping_choice(dir: &Path) -> Result<MappingChoice> {
    let path = dir.join("choice.json");
    let v: MappingChoiceFile = serde_json::from_str(
        &std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{}: not a mapping choice", path.display()))?;
    let (steps, gain) = (v.chosen_steps, v.chosen_gain);
    let row = v
        .validation
        .iter()
        .find(|r| r.steps == steps && r.expression_gain == gain)
        .with_context(|| {
            format!(
                "{}: no row for {steps} steps at gain {gain}",
                path.display()
            )
        })?;
    Ok(MappingChoice {
        steps,
        expression_gain: gain,
        accuracy: row.accuracy,
        error: row.expression_mse_vs_human_reading,
    })
}

/// Records `choice` in `etm`'s `refine.json` (the default learning rate), which `imitate` and
/// `eval imitation` then follow.
pub fn write_into_etm(etm: &Path, choice: &MappingChoice, chosen_by: &str) -> Result<()> {
    let refine = RefineOptions {
        steps: choice.steps,
        ..Default::default()
    };
    crate::transfer::write_refinement(etm, &refine, choice.expression_gain, chosen_by)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_go_to_the_highest_accuracy_then_the_lower_error_then_the_first() {
        assert_eq!(
            best_by_validation([(0.5, 0.01), (0.6, 0.02), (0.4, 0.0)]),
            Some(1)
        );
        assert_eq!(
            best_by_validation([(0.6, 0.02), (0.6, 0.01), (0.6, 0.01)]),
            Some(1)
        );
        assert_eq!(best_by_validation(std::iter::empty()), None);
    }

    #[test]
    fn the_grid_puts_fewer_steps_then_smaller_gains_first_and_refuses_bad_gains() {
        assert_eq!(
            grid(&[25, 0, 25], &[2.0, 1.0]).unwrap(),
            vec![(0, 1.0), (0, 2.0), (25, 1.0), (25, 2.0)]
        );
        for bad in [0.0, -1.0, f64::NAN, 9.0] {
            let err = format!("{:#}", grid(&[0], &[bad]).unwrap_err());
            assert!(err.contains("expression gain"), "{bad}: {err}");
        }
        assert!(grid(&[], &[1.0]).is_err());
    }

    #[test]
    fn a_choice_written_before_gains_existed_reads_as_gain_one() {
        let dir = std::env::temp_dir().join(format!("facetwin-mapchoice-{}", std::process::id()));
        write_choice(
            &dir,
            &serde_json::json!({
                "chosen_steps": 25,
                "validation": [
                    {"steps": 0, "accuracy": 0.5, "expression_mse_vs_human_reading": 0.01},
                    {"steps": 25, "accuracy": 0.6, "expression_mse_vs_human_reading": 0.009},
                ],
            }),
        )
        .unwrap();
        let c = read_mapping_choice(&dir).unwrap();
        assert_eq!(
            c,
            MappingChoice {
                steps: 25,
                expression_gain: 1.0,
                accuracy: 0.6,
                error: 0.009
            }
        );
        std::fs::write(dir.join("choice.json"), "{\"chosen_steps\": 3}").unwrap();
        let err = format!("{:#}", read_mapping_choice(&dir).unwrap_err());
        assert!(err.contains("no row for 3 steps"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
