//! An EDM folder holds one trained network (`edm.safetensors` + `config.json`, [`edm_train::save`])
//! or an ensemble of them: `ensemble.json` names member folders (relative to the ensemble's
//! folder, or absolute), and the ensemble's reading of an image is the mean of its members'
//! predictions (`e`, `p`, `m` and the reconstructed landmarks, component by component).
//!
//! Why: EDMs trained alike but from different seeds read the twin differently enough to move the
//! imitation accuracy by 25 points on the validation prototypes (`docs/edm_choice.json`). Their
//! mean has the members' bias and less of their seed-to-seed variance; whether it imitates
//! better than the best single member is measured, not assumed (`experiment paper` offers it as
//! one more candidate to its validation choice).
//!
//! Every member must read the same representation: the same image size and the same `e`, `p`
//! and `m` dimensions (checked on load, with the member's folder in the error). A folder's
//! calibrated neutral (`human_neutral.json`) belongs to the folder: an ensemble is calibrated
//! on its mean reading, its members' own calibrations are not used.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::edm::Edm;
use crate::edm_train::{self, Prediction, SavedConfig};
use crate::error::{ModelsError, Result};
use crate::head::HeadModel;

/// The file that makes a folder an ensemble.
pub const ENSEMBLE_FILE: &str = "ensemble.json";

/// `ensemble.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EnsembleFile {
    /// Member folders, each a single EDM, relative to the ensemble's folder (or absolute).
    pub members: Vec<String>,
}

/// The single-EDM folders `dir` reads through: `dir` itself, or an ensemble's members.
pub fn member_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let file = dir.join(ENSEMBLE_FILE);
    if !file.exists() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let text = std::fs::read_to_string(&file).map_err(|e| ModelsError::io(&file, e))?;
    let f: EnsembleFile = serde_json::from_str(&text)
        .map_err(|e| ModelsError::storage(&file, format!("not an EDM ensemble: {e}")))?;
    if f.members.is_empty() {
        return Err(ModelsError::BadParams {
            what: "EDM ensemble members",
            expected: format!("at least one member folder in {}", file.display()),
            got: "none".into(),
        });
    }
    // Resolved where they exist, so errors name the member's own folder, not `ens/../x`.
    let members: Vec<PathBuf> = f
        .members
        .iter()
        .map(|m| {
            let p = dir.join(m);
            p.canonicalize().unwrap_or(p)
        })
        .collect();
    for m in &members {
        if m.join(ENSEMBLE_FILE).exists() {
            return Err(ModelsError::BadParams {
                what: "EDM ensemble member",
                expected: format!("a single EDM folder (in {})", file.display()),
                got: format!("{}, itself an ensemble", m.display()),
            });
        }
    }
    Ok(members)
}

/// Writes `dir/ensemble.json` naming `members` (existing folders), relative to `dir`, so the
/// ensemble and its members can be moved together.
pub fn write_ensemble(dir: &Path, members: &[PathBuf]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ModelsError::io(dir, e))?;
    let base = dir.canonicalize().map_err(|e| ModelsError::io(dir, e))?;
    let mut names = Vec::new();
    for m in members {
        let abs = m.canonicalize().map_err(|e| ModelsError::io(m, e))?;
        names.push(relative_to(&abs, &base).display().to_string());
    }
    let f = EnsembleFile { members: names };
    let path = dir.join(ENSEMBLE_FILE);
    let text =
        serde_json::to_string_pretty(&f).map_err(|e| ModelsError::storage(&path, e.to_string()))?;
    std::fs::write(&path, text).map_err(|e| ModelsError::io(&path, e))
}

/// `path` as seen from `base` (both absolute, or both relative to one folder): `../x/y` style when
/// they share a prefix, else `path` unchanged.
fn relative_to(path: &Path, base: &Path) -> PathBuf {
    let (p, b): (Vec<_>, Vec<_>) = (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return path.to_path_buf();
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c);
    }
    out
}

/// A loaded EDM folder: one network or an ensemble.
pub struct LoadedEdm {
    members: Vec<(Edm, SavedConfig)>,
}

impl LoadedEdm {
    /// Loads `dir` ([`member_dirs`]), checking that the members read one representation.
    pub fn load(dir: &Path) -> Result<Self> {
        let key = |c: &crate::edm::EdmConfig| {
            format!("{} px, e {}, m {}", c.image_size, c.expr_dims, c.shape_dims)
        };
        let mut members: Vec<(Edm, SavedConfig)> = Vec::new();
        for m in member_dirs(dir)? {
            let (model, saved) = edm_train::load(&m)?;
            if let Some((_, first)) = members.first()
                && key(&first.edm) != key(&saved.edm)
            {
                return Err(ModelsError::BadParams {
                    what: "EDM ensemble member",
                    expected: key(&first.edm),
                    got: format!("{} ({})", key(&saved.edm), m.display()),
                });
            }
            members.push((model, saved));
        }
        Ok(Self { members })
    }

    /// The first member's configuration (every member shares its image size and dimensions).
    pub fn saved(&self) -> &SavedConfig {
        // `load` never returns an empty ensemble.
        &self.members[0].1
    }

    /// The number of networks.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Always false: a loaded EDM has at least one network.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// The mean of the members' predictions ([`edm_train::infer`]) for `images`.
    pub fn infer(&self, head: &HeadModel, images: &[f32], n: usize) -> Result<Vec<Prediction>> {
        let mut out: Vec<Prediction> = Vec::new();
        for (model, saved) in &self.members {
            let p = edm_train::infer(model, &saved.edm, head, images, n)?;
            if out.is_empty() {
                out = p;
                continue;
            }
            for (a, b) in out.iter_mut().zip(&p) {
                add(&mut a.expression, &b.expression);
                add(&mut a.pose, &b.pose);
                add(&mut a.shape, &b.shape);
                for (x, y) in a.landmarks.iter_mut().zip(&b.landmarks) {
                    x[0] += y[0];
                    x[1] += y[1];
                }
            }
        }
        // Dividing by 1 is exact: a single EDM reads as itself.
        let k = self.members.len() as f64;
        for p in &mut out {
            let values = p
                .expression
                .iter_mut()
                .chain(&mut p.pose)
                .chain(&mut p.shape);
            for v in values.chain(p.landmarks.iter_mut().flatten()) {
                *v /= k;
            }
        }
        Ok(out)
    }
}

fn add(a: &mut [f64], b: &[f64]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_out_of_the_ensemble_folder() {
        assert_eq!(
            relative_to(
                Path::new("/r/edm_seed-0/edm"),
                Path::new("/r/edm_ensemble/edm")
            ),
            PathBuf::from("../../edm_seed-0/edm")
        );
        assert_eq!(
            relative_to(Path::new("/r/e/member-0"), Path::new("/r/e")),
            PathBuf::from("member-0")
        );
        assert_eq!(
            relative_to(Path::new("rel/a"), Path::new("/abs")),
            PathBuf::from("rel/a")
        );
    }

    #[test]
    fn a_folder_without_ensemble_json_is_its_own_only_member() {
        let dir = std::env::temp_dir().join(format!("facetwin-ens-single-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(member_dirs(&dir).unwrap(), vec![dir.clone()]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_empty_or_nested_ensemble_is_refused_with_its_file_named() {
        let dir = std::env::temp_dir().join(format!("facetwin-ens-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("inner")).unwrap();
        write_ensemble(&dir, &[]).unwrap();
        let e = member_dirs(&dir).unwrap_err().to_string();
        assert!(e.contains("ensemble.json") && e.contains("none"), "{e}");
        std::fs::create_dir_all(dir.join("x")).unwrap();
        write_ensemble(&dir.join("inner"), &[dir.join("x")]).unwrap();
        write_ensemble(&dir, &[dir.join("inner")]).unwrap();
        assert!(write_ensemble(&dir, &[dir.join("missing")]).is_err());
        let e = member_dirs(&dir).unwrap_err().to_string();
        assert!(e.contains("itself an ensemble"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
