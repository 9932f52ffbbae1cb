//! Choosing, on validation prototypes, how an ETM folder maps a human's reading to a command:
//! the refinement's step count and the expression gain ([`crate::transfer`]).
//!
//! Every candidate `(steps, gain)` runs `eval imitation` on the validation prototypes (faces of
//! morphologies no model trained on, and not the test prototypes: test data chooses nothing);
//! the one with the highest accuracy wins, ties going to the lower expression error against the
//! human's reading, then to fewer steps, then to the smaller gain.
//!
//! **A gain must convince the outside judge.** The accuracy above is the pipeline's own EDM's
//! reading, which the ETM was trained through, so asking the ETM for an exaggerated expression
//! can raise it while the face shows the expression no better and moves away from the human's
//! reading (docs/expression-transfer.md measures both). So a gain above 1 is a candidate only
//! where the FER-2013 judge of real photographs ([`facetwin_judging`]), which nothing trains on,
//! recognises more of the validation imitations than at gain 1 with the same step count; gain 1
//! is always in the grid for that comparison. This is the one choice that judge takes part in,
//! and it is made on validation prototypes only.
//!
//! `experiment paper` runs it for each candidate EDM's chosen ETM, and `facetwin eval
//! choose-mapping` for any ETM folder (`--write` then records the choice in the folder's
//! `refine.json`, which `imitate` and `eval imitation` follow).

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_models::refine::RefineOptions;
use serde::{Deserialize, Serialize};

use crate::transfer::{MappingOverride, check_gain};

/// `eval imitation` of `etm` under `mapping` on the validation prototypes, into `dir`: our
/// row's accuracy and its expression error against the human's reading, and the FER judge's
/// accuracy on the same imitations.
pub fn validation_score(
    protos_val: &Path,
    edm: &Path,
    etm: &Path,
    mapping: MappingOverride,
    twin: &mut facetwin_sim::FaceSim,
    dir: &Path,
) -> Result<crate::eval_imitation::OursScore> {
    crate::eval_imitation::run(protos_val, edm, etm, None, mapping, twin, dir)
}

/// The candidates a gain may be chosen from ([module docs](self)): every gain-1 candidate, and
/// a candidate of another gain only where the judge's accuracy `fer` is above that of gain 1 at
/// the same step count. `candidates` are `(steps, gain, fer)`.
fn eligible(candidates: &[(usize, f64, f64)]) -> Vec<bool> {
    candidates
        .iter()
        .map(|&(steps, gain, fer)| {
            gain == 1.0
                || candidates
                    .iter()
                    .find(|c| c.0 == steps && c.1 == 1.0)
                    .is_some_and(|base| fer > base.2)
        })
        .collect()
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
    /// The FER judge's accuracy on the candidate's imitations (absent in a file written before
    /// it took part in the choice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fer_accuracy: Option<f64>,
    /// Whether the gain rule let the candidate be chosen (absent in older files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    eligible: Option<bool>,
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

/// The candidates in the order ties are broken in: fewer steps first, then smaller gains. Gain 1
/// is always among them.
fn grid(steps: &[usize], gains: &[f64]) -> Result<Vec<(usize, f64)>> {
    let mut steps = steps.to_vec();
    steps.sort_unstable();
    steps.dedup();
    let mut gains = gains.to_vec();
    for g in &gains {
        check_gain(*g, "choose-mapping")?;
    }
    // Gain 1 is what every other gain is judged against (module docs).
    gains.push(1.0);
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
        let v = validation_score(protos_val, edm, etm, mapping, twin, &sub)?;
        eprintln!(
            "[choose-mapping] {n} steps, gain {g}: {:.1} % (e MSE {:.4}; FER judge {:.1} %)",
            100.0 * v.accuracy,
            v.expression_mse_vs_human_reading,
            100.0 * v.fer_accuracy
        );
        scored.push((
            MappingChoice {
                steps: n,
                expression_gain: g,
                accuracy: v.accuracy,
                error: v.expression_mse_vs_human_reading,
            },
            v.fer_accuracy,
        ));
    }
    let ok = eligible(
        &scored
            .iter()
            .map(|(c, fer)| (c.steps, c.expression_gain, *fer))
            .collect::<Vec<_>>(),
    );
    let pool: Vec<&(MappingChoice, f64)> = scored
        .iter()
        .zip(&ok)
        .filter_map(|(s, ok)| ok.then_some(s))
        .collect();
    let best = best_by_validation(pool.iter().map(|s| (s.0.accuracy, s.0.error)))
        .map(|i| pool[i].0)
        .context("no candidate mapping")?;
    let file = MappingChoiceFile {
        chosen_steps: best.steps,
        chosen_gain: best.expression_gain,
        etm: etm.display().to_string(),
        validation_prototypes: protos_val.display().to_string(),
        criterion: "imitation accuracy on the validation prototypes (ties: lower e error vs the human's reading, then fewer steps, then the smaller gain); a gain above 1 only where the FER-2013 judge recognises more imitations than at gain 1 with the same steps".into(),
        validation: scored
            .iter()
            .zip(&ok)
            .map(|((s, fer), ok)| CandidateRow {
                steps: s.steps,
                expression_gain: s.expression_gain,
                accuracy: s.accuracy,
                expression_mse_vs_human_reading: s.error,
                fer_accuracy: Some(*fer),
                eligible: Some(*ok),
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
        // Gain 1 joins a grid without it: it is what the other gains are judged against.
        assert_eq!(grid(&[0], &[2.0]).unwrap(), vec![(0, 1.0), (0, 2.0)]);
        for bad in [0.0, -1.0, f64::NAN, 9.0] {
            let err = format!("{:#}", grid(&[0], &[bad]).unwrap_err());
            assert!(err.contains("expression gain"), "{bad}: {err}");
        }
        assert!(grid(&[], &[1.0]).is_err());
    }

    #[test]
    fn a_gain_is_eligible_only_where_the_outside_judge_recognises_more_than_at_gain_one() {
        // (steps, gain, FER accuracy)
        let c = [
            (0, 1.0, 0.20),
            (0, 1.5, 0.20),
            (0, 2.0, 0.25),
            (25, 1.0, 0.30),
            (25, 2.0, 0.28),
        ];
        assert_eq!(eligible(&c), vec![true, false, true, true, false]);
        // Without a gain-1 candidate at its step count nothing vouches for a gain.
        assert_eq!(eligible(&[(5, 2.0, 0.9)]), vec![false]);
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
