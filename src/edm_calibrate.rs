//! `facetwin edm calibrate`: the EDM's reading of a neutral human face, so that a human's
//! expression is read relative to a neutral face, as the twin's is.
//!
//! The ETM's representation is an expression relative to a neutral face. For the twin, that
//! neutral is the EDM's reading of the twin's own settled neutral face
//! ([`EdmReader::relative_to_twin`](crate::edm_cmd::EdmReader::relative_to_twin)). A person being
//! imitated shows one image and no neutral one, so the neutral is the population's: the mean
//! reading of the neutral faces of a prototype set (many morphologies, every AU zero) that the
//! EDM did not train on and no evaluation uses. Without it the EDM's bias on neutral faces reads as
//! an expression, and the ETM spends the twin's range reproducing that bias. The file
//! (`human_neutral.json` beside the weights) is read by every [`EdmReader::load`]
//! (crate::edm_cmd::EdmReader::load): the human readings of `train etm --human-faces`,
//! `imitate` and `eval imitation`. Readings relative to the twin are unaffected.

use std::path::Path;

use anyhow::{Context, Result, bail};
use facetwin_recordings::export::read_safetensors_header;
use serde::{Deserialize, Serialize};

/// The calibration file's name in an EDM's folder.
pub const FILE: &str = "human_neutral.json";

/// The EDM's mean reading of neutral human faces, and where it was measured.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct HumanNeutral {
    /// Mean expression reading (the EDM's `e`, AUs) of the neutral faces.
    pub expression: Vec<f64>,
    /// Its standard error per AU (standard deviation over the faces / sqrt(count)).
    pub standard_error: Vec<f64>,
    /// The prototype set it was measured on (its folder name and the SHA-256 of its faces file).
    pub faces: String,
    pub faces_sha256: String,
    /// Neutral faces read (one per morphology).
    pub neutral_faces: usize,
}

/// The calibration of the EDM in `edm_dir`, if it has one; a file of another EDM's size is refused.
pub fn load(edm_dir: &Path, expr_dims: usize) -> Result<Option<HumanNeutral>> {
    let path = edm_dir.join(FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let n: HumanNeutral = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a calibration", path.display()))?;
    if n.expression.len() != expr_dims {
        bail!(
            "{}: {} expression dimensions, the EDM has {expr_dims}; rerun `facetwin edm calibrate`",
            path.display(),
            n.expression.len()
        );
    }
    Ok(Some(n))
}

/// Reads the neutral faces of the prototype set `faces_dir` with the EDM in `edm_dir` (without
/// any earlier calibration) and writes their mean reading to `edm_dir/human_neutral.json`.
pub fn calibrate(edm_dir: &Path, faces_dir: &Path) -> Result<HumanNeutral> {
    let path = faces_dir.join("faces.safetensors");
    let (header, start) = read_safetensors_header(&path)?;
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let (_, class) =
        crate::eval::tensor_f32(&bytes, &header, start, "class").with_context(|| {
            format!(
                "{}: not a prototype set (`faces generate --prototypes N`)",
                path.display()
            )
        })?;
    let pngs = crate::edm_cmd::face_pngs(&bytes, &header, start)?;
    if pngs.len() != class.len() {
        bail!(
            "{}: {} images for {} faces",
            path.display(),
            pngs.len(),
            class.len()
        );
    }
    let neutral = crate::faces::PROTOTYPES
        .iter()
        .position(|p| p.0 == "neutral")
        .context("no neutral prototype")? as f64;
    let mut images = Vec::new();
    for (i, (png, c)) in pngs.iter().zip(&class).enumerate() {
        if *c == neutral {
            images.push(
                crate::image::decode(png)
                    .with_context(|| format!("{}: image {i}", path.display()))?,
            );
        }
    }
    if images.len() < 2 {
        bail!(
            "{}: {} neutral faces; calibrating needs at least 2 (one per morphology)",
            path.display(),
            images.len()
        );
    }
    let reader = crate::edm_cmd::EdmReader::load_uncalibrated(edm_dir)?;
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
        faces_sha256: facetwin_recordings::fsutil::sha256_hex(&bytes),
        neutral_faces: readings.len(),
    };
    let target = edm_dir.join(FILE);
    facetwin_recordings::fsutil::atomic_write(
        &target,
        serde_json::to_string_pretty(&out)?.as_bytes(),
    )
    .with_context(|| format!("cannot write {}", target.display()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_edm_without_a_calibration_reads_raw_and_a_wrong_sized_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("facetwin-cal-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert!(load(&dir, 20).unwrap().is_none());
        let n = HumanNeutral {
            expression: vec![0.1; 3],
            standard_error: vec![0.01; 3],
            faces: "cal".into(),
            faces_sha256: "00".into(),
            neutral_faces: 30,
        };
        std::fs::write(dir.join(FILE), serde_json::to_string(&n).unwrap()).unwrap();
        assert_eq!(load(&dir, 3).unwrap(), Some(n));
        let err = load(&dir, 20).unwrap_err().to_string();
        assert!(
            err.contains("3 expression dimensions, the EDM has 20"),
            "{err}"
        );
        std::fs::write(dir.join(FILE), "{").unwrap();
        assert!(load(&dir, 3).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
