//! `human_neutral.json` beside an EDM's weights: the EDM's mean reading of neutral human faces,
//! which human faces are read relative to ([`EdmReader::load`](crate::edm::EdmReader::load));
//! `edm_calibrate` measures it. This file is only the format.

use std::path::Path;

use crate::error::{Context, Result, bail};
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

/// Writes `n` into `edm_dir` (atomically).
pub fn save(edm_dir: &Path, n: &HumanNeutral) -> Result<()> {
    let target = edm_dir.join(FILE);
    facetwin_recordings::fsutil::atomic_write(&target, serde_json::to_string_pretty(n)?.as_bytes())
        .with_context(|| format!("cannot write {}", target.display()))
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
