//! `facetwin edm calibrate`: the EDM's reading of a neutral human face, so that a human's
//! expression is read relative to a neutral face, as the twin's is.
//!
//! The ETM's representation is an expression relative to a neutral face. For the twin, that
//! neutral is the EDM's reading of the twin's own settled neutral face
//! ([`EdmReader::relative_to_twin`](crate::edm::EdmReader::relative_to_twin)). A person being
//! imitated shows one image and no neutral one, so the neutral is the population's: the mean
//! reading of the neutral faces of a prototype set (many morphologies, every AU zero) that the
//! EDM did not train on and no evaluation uses. Without it the EDM's bias on neutral faces reads as
//! an expression, and the ETM spends the twin's range reproducing that bias. The result
//! (`human_neutral.json` beside the weights, [`crate::human_neutral`]) is read by every
//! [`EdmReader::load`](crate::edm::EdmReader::load): the human readings of `train etm
//! --human-faces`, `imitate` and `eval imitation`. Readings relative to the twin are unaffected.

use std::path::Path;

use crate::error::{Context, Result, bail};

use crate::human_neutral::HumanNeutral;
use crate::prototype_set::PrototypeSet;

/// Reads the neutral faces of the prototype set `faces_dir` with the EDM in `edm_dir` (without
/// any earlier calibration) and writes their mean reading to `edm_dir/human_neutral.json`.
pub fn calibrate(edm_dir: &Path, faces_dir: &Path) -> Result<HumanNeutral> {
    let set = PrototypeSet::open(faces_dir)?;
    let neutral = crate::faces::PROTOTYPES
        .iter()
        .position(|p| p.0 == "neutral")
        .context("no neutral prototype")?;
    let images: Vec<_> = set
        .images()?
        .into_iter()
        .zip(&set.class)
        .filter(|(_, c)| **c == neutral)
        .map(|(img, _)| img)
        .collect();
    if images.len() < 2 {
        bail!(
            "{}: {} neutral faces; calibrating needs at least 2 (one per morphology)",
            set.path.display(),
            images.len()
        );
    }
    let reader = crate::edm::EdmReader::load_uncalibrated(edm_dir)?;
    let readings: Vec<Vec<f64>> = reader
        .predict(&images)?
        .into_iter()
        .map(|p| p.expression)
        .collect();
    let n = readings.len() as f64;
    let dims = readings[0].len();
    let mean: Vec<f64> = (0..dims)
        .map(|k| readings.iter().map(|r| r[k]).sum::<f64>() / n)
        .collect();
    let standard_error = (0..dims)
        .map(|k| {
            let var = readings
                .iter()
                .map(|r| (r[k] - mean[k]).powi(2))
                .sum::<f64>()
                / (n - 1.0);
            (var / n).sqrt()
        })
        .collect();
    let out = HumanNeutral {
        expression: mean,
        standard_error,
        faces: faces_dir.file_name().map_or_else(
            || faces_dir.display().to_string(),
            |d| d.to_string_lossy().into_owned(),
        ),
        faces_sha256: set.sha256(),
        neutral_faces: readings.len(),
    };
    crate::human_neutral::save(edm_dir, &out)?;
    Ok(out)
}
