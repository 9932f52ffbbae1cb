//! `facetwin dataset landmarks DIR --from PTS_DIR`: attaches a detector's landmarks to a dataset
//! that has none (a real collection, `generate --bus serial:… --camera-cmd …`, stores its frames
//! with every landmark marked not visible), so that `identify`, `fit` and `faces from-dataset`
//! work on real data.
//!
//! Input: iBUG 68-point `.pts` files (the 300-W format every common detector writes), one per
//! frame, named by the sample index: the trailing digits of the file stem are the index
//! (`000012.pts`, `frame-12.pts` and `sample_000012.pts` all belong to sample 12). A point is
//! marked visible when it lies inside the image; the two pupil points (68, 69) are not in the
//! iBUG scheme and stay not visible; 3D landmarks stay as they are (none for a real robot).
//!
//! Crash safety: the whole dataset is rewritten into `DIR.landmarks-tmp/` (shards, checksums,
//! manifest, all through `facetwin-recordings`), checked, and only then swapped in for `DIR`;
//! a killed run leaves `DIR` as it was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use facetwin_recordings::{Dataset, Manifest, StatusFilter};

use crate::error::{CollectError, Result};

/// Puts a detector's `points` into a sample's landmarks (grown to hold them): a point is visible
/// where it lies inside the `width_px × height_px` image, every landmark after them is not.
pub fn place_points(
    px: &mut Vec<[f64; 2]>,
    visible: &mut Vec<bool>,
    points: &[[f64; 2]],
    width_px: u32,
    height_px: u32,
) {
    let n = px.len().max(points.len());
    px.resize(n, [0.0; 2]);
    visible.resize(n, false);
    let (w, h) = (f64::from(width_px), f64::from(height_px));
    for (l, q) in points.iter().enumerate() {
        px[l] = *q;
        visible[l] = q[0] >= 0.0 && q[1] >= 0.0 && q[0] < w && q[1] < h;
    }
    for v in visible.iter_mut().skip(points.len()) {
        *v = false;
    }
}

/// Fails with [`CollectError::NoLandmarks`] when no sample of the dataset has a visible landmark.
pub fn ensure_landmarks(dir: &Path) -> Result<()> {
    let ds = Dataset::open(dir)?;
    for meta in ds.metadata(StatusFilter::All) {
        if meta?.sample.landmarks_visible.iter().any(|&v| v) {
            return Ok(());
        }
    }
    Err(CollectError::NoLandmarks {
        dir: dir.to_path_buf(),
    })
}

/// The `.pts` files of a folder by the sample index their stem ends in.
fn pts_files(dir: &Path) -> Result<BTreeMap<u64, PathBuf>> {
    let mut out = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(CollectError::io("cannot read", dir))?;
    for e in entries {
        let p = e.map_err(CollectError::io("cannot read", dir))?.path();
        if p.extension().and_then(|x| x.to_str()) != Some("pts") {
            continue;
        }
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let digits: String = stem
            .chars()
            .rev()
            .take_while(char::is_ascii_digit)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        let Ok(i) = digits.parse::<u64>() else {
            return Err(CollectError::PtsWithoutIndex { path: p });
        };
        if let Some(prev) = out.insert(i, p.clone()) {
            return Err(CollectError::PtsTwice {
                index: i,
                first: prev,
                second: p,
            });
        }
    }
    Ok(out)
}

/// What [`attach`] did.
pub struct AttachReport {
    pub attached: u64,
    pub without_pts: u64,
    pub unused_pts: usize,
}

pub fn attach(dir: &Path, pts_dir: &Path) -> Result<AttachReport> {
    let ds = Dataset::open(dir)?;
    let files = pts_files(pts_dir)?;
    if files.is_empty() {
        return Err(CollectError::NoPtsFiles {
            dir: pts_dir.to_path_buf(),
        });
    }
    let mut points = BTreeMap::new();
    for (i, p) in &files {
        let text = std::fs::read_to_string(p).map_err(CollectError::io("cannot read", p))?;
        points.insert(*i, facetwin_instruments::pts::parse(&text, p)?);
    }
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let tmp = dir.with_file_name(format!("{name}.landmarks-tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    let old = ds.manifest().clone();
    let mut m = Manifest::create(&tmp, old.spec())?;
    let mut report = AttachReport {
        attached: 0,
        without_pts: 0,
        unused_pts: 0,
    };
    let bar = indicatif::ProgressBar::new(ds.len());
    let mut used = 0usize;
    let mut writer: Option<(u64, facetwin_recordings::ShardWriter)> = None;
    for s in ds.samples(StatusFilter::All) {
        let mut s = s?;
        let k = s.index / m.shard_size.max(1);
        if writer.as_ref().is_none_or(|(wk, _)| *wk != k) {
            if let Some((_, w)) = writer.take() {
                m.record_shard(&tmp, w.finish()?)?;
            }
            writer = Some((k, m.shard_writer(&tmp, k)?));
        }
        if let Some(p) = points.get(&s.index) {
            used += 1;
            let n = s.landmarks_px.len().max(p.len());
            s.landmarks_px.resize(n, [0.0; 2]);
            s.landmarks_visible.resize(n, false);
            s.landmarks_world_m.resize(n, [0.0; 3]);
            place_points(
                &mut s.landmarks_px,
                &mut s.landmarks_visible,
                p,
                s.camera.width_px,
                s.camera.height_px,
            );
            report.attached += 1;
        } else {
            report.without_pts += 1;
        }
        if let Some((_, w)) = writer.as_mut() {
            w.write(&s)?;
        }
        bar.inc(1);
    }
    if let Some((_, w)) = writer.take() {
        m.record_shard(&tmp, w.finish()?)?;
    }
    bar.finish_and_clear();
    report.unused_pts = points.len() - used;
    let check = facetwin_recordings::verify::verify(&tmp)?;
    if !check.is_ok() {
        return Err(CollectError::RewrittenDoesNotVerify {
            dir: tmp,
            report: check.to_string(),
        });
    }
    // Swap: DIR → DIR.landmarks-old, tmp → DIR, then remove the old one.
    let old_dir = dir.with_file_name(format!("{name}.landmarks-old"));
    let _ = std::fs::remove_dir_all(&old_dir);
    std::fs::rename(dir, &old_dir).map_err(CollectError::io("cannot move", dir))?;
    std::fs::rename(&tmp, dir).map_err(|source| CollectError::Move {
        from: tmp.clone(),
        to: dir.to_path_buf(),
        source,
    })?;
    std::fs::remove_dir_all(&old_dir).map_err(CollectError::io("cannot remove", &old_dir))?;
    Ok(report)
}
