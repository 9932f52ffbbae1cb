//! Identification in a landmark detector's space (`identify --landmarks detector`).
//!
//! A real collection has no vertex projections: its landmarks come from a detector run on the
//! camera's frames, and a detector has its own bias on a silicone face (where it puts the jaw line,
//! the lip contour, the brow) and its own noise (dlib's 68 points are whole pixels). Comparing such
//! landmarks with the twin's exact projections would fit the twin to the detector's bias. So in this
//! space both sides go through the same detector (the 68-point iBUG model of `facetwin-instruments`):
//! - the robot's frames (the dataset's own images) are detected here, whatever landmarks the dataset
//!   stores, so that both sides use the same detector with the same settings;
//! - the twin's renders of the same commands are detected too. The **label gap** of the twin, its
//!   detected minus its exact landmarks, is measured per sample at the base description.
//!
//! The fit itself stays on exact projections, which are smooth in the parameters (a finite
//! difference of a whole-pixel detector would be noise): each recorded detector point is moved by
//! the twin's own gap at the same command, `target = detected(robot) − (detected(twin) −
//! exact(twin))`, so that the exact projection is asked to land where the detector says, less what
//! the detector would add on the twin. This holds the gap at the base description's; a fitted twin
//! looks alike enough that its gap differs little, and the scores do not rely on it: the
//! before/after errors are measured by rendering the base and the fitted twin and detecting them,
//! against the robot's detected points, all in the detector's pixels.
//!
//! Only the 68 iBUG points take part (the twin's two pupil points have no detector counterpart).

use facetwin_instruments::{Detector, RgbView};
use facetwin_recordings::{Dataset, SampleStatus, StatusFilter};
use serde::{Deserialize, Serialize};

use crate::error::Result;

use super::params::CameraPose;
use super::simulate::Recorded;

/// Points of the detector's scheme (iBUG 68), the first 68 of the twin's landmarks.
pub const POINTS: usize = facetwin_instruments::detector::POINTS;

/// Which landmarks identify compares (the command line names them with its `--landmarks`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LandmarkSpace {
    /// The dataset's stored landmarks against the twin's exact vertex projections.
    #[default]
    Exact,
    /// The detector's points on the dataset's frames against the detector's points on the
    /// twin's renders (module docs).
    Detector,
}

/// The detector identify uses on frames `size_px` wide: below 256 px the image is doubled first
/// (dlib's face window is 80 px, and its points are whole pixels of the image it sees, so the
/// doubling also halves their rounding), the same on both sides of the comparison.
pub fn open_for(size_px: u32) -> Result<Detector> {
    Ok(Detector::open_default()?.with_upsample(u32::from(size_px < 256)))
}

/// The detector's 68 points of one image, `None` when it finds no face.
pub fn detect(
    det: &Detector,
    width_px: u32,
    height_px: u32,
    rgb: &[u8],
) -> Result<Option<Vec<[f64; 2]>>> {
    let view = RgbView::new(width_px, height_px, rgb)?;
    Ok(det.detect(&view).into_iter().next().map(|f| f.points_px))
}

/// Every twin render through the detector, in order.
pub fn detect_renders(
    det: &Detector,
    images: &[facetwin_sim::RgbImage],
) -> Result<Vec<Option<Vec<[f64; 2]>>>> {
    images
        .iter()
        .map(|im| detect(det, im.width, im.height, &im.data))
        .collect()
}

/// The recorded samples relabelled by the detector on the dataset's own frames: the 68 points,
/// visible where inside the image, the pupils not. Samples whose frame has no face are left out;
/// their indices come back second.
pub fn relabel(
    dir: &std::path::Path,
    det: &Detector,
    rec: Vec<Recorded>,
) -> Result<(Vec<Recorded>, Vec<u64>)> {
    let ds = Dataset::open(dir)?;
    let mut found = std::collections::BTreeMap::new();
    let wanted: std::collections::BTreeSet<u64> = rec.iter().map(|r| r.index).collect();
    for s in ds.samples(StatusFilter::Only(SampleStatus::Ok)) {
        let s = s?;
        if !wanted.contains(&s.index) {
            continue;
        }
        let img = facetwin_recordings::image_decode::decode_rgb(&s.image)?;
        found.insert(
            s.index,
            detect(det, img.width_px, img.height_px, &img.data)?,
        );
    }
    let mut out = Vec::with_capacity(rec.len());
    let mut missed = Vec::new();
    for mut r in rec {
        let Some(Some(points)) = found.remove(&r.index) else {
            missed.push(r.index);
            continue;
        };
        crate::pts_landmarks::place_points(
            &mut r.px,
            &mut r.visible,
            &points,
            r.width_px,
            r.height_px,
        );
        out.push(r);
    }
    Ok((out, missed))
}

/// The twin's exact landmarks of the detector's scheme, projected.
pub fn exact_px(cam: &CameraPose, world: &[Vec<[f64; 3]>], rec: &[Recorded]) -> Vec<Vec<[f64; 2]>> {
    world
        .iter()
        .zip(rec)
        .map(|(w, s)| {
            let (wd, ht) = (f64::from(s.width_px), f64::from(s.height_px));
            w.iter()
                .take(POINTS)
                .map(|p| cam.project(*p, wd, ht))
                .collect()
        })
        .collect()
}

/// How far the detector's points sit from the twin's exact ones (px).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LabelGap {
    /// Mean distance over every point of every sample the detector found a face in.
    pub mean_px: f64,
    pub p90_px: f64,
    pub max_px: f64,
    /// The mean gap vector `[x, y]`: its systematic part (a shift of the whole face).
    pub mean_vector_px: [f64; 2],
    /// Mean distance per region of the iBUG scheme (jaw line, brows, nose, eyes, mouth).
    pub regions: Vec<(String, f64)>,
    pub samples: usize,
    /// Twin renders in which the detector found no face.
    pub missed: usize,
}

/// The label gap an identification in the detector's space measured.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GapReport {
    /// The base twin at its neutral command.
    pub neutral: LabelGap,
    /// The base twin over the fit samples' commands (what the fit's targets were moved by).
    pub commands: LabelGap,
    /// The fitted twin over the same commands (how far the gap moved with the fit).
    pub fitted_commands: Option<LabelGap>,
}

impl GapReport {
    /// The report's section.
    pub fn markdown(&self) -> String {
        let mut md = String::from(
            "## The label gap: the detector's landmarks against the twin's exact ones\n\n\
             What a real collection's labels add: the 68-point detector on the twin's own renders, \
             against the twin's exact landmark projections (px).\n\n\
             | twin | renders | no face | mean | p90 | max | mean vector (x, y) |",
        );
        for (name, _, _) in REGIONS {
            md.push_str(&format!(" {name} |"));
        }
        md.push_str("\n|---|---|---|---|---|---|---|");
        md.push_str(&"---|".repeat(REGIONS.len()));
        md.push('\n');
        let mut row = |what: &str, g: &LabelGap| {
            md.push_str(&format!(
                "| {what} | {} | {} | {:.2} | {:.2} | {:.2} | ({:+.2}, {:+.2}) |",
                g.samples + g.missed,
                g.missed,
                g.mean_px,
                g.p90_px,
                g.max_px,
                g.mean_vector_px[0],
                g.mean_vector_px[1]
            ));
            for (_, v) in &g.regions {
                md.push_str(&format!(" {v:.2} |"));
            }
            md.push('\n');
        };
        row("base, neutral", &self.neutral);
        row("base, fit commands", &self.commands);
        if let Some(f) = &self.fitted_commands {
            row("fitted, fit commands", f);
        }
        md
    }
}

/// The iBUG 68 regions by point range.
pub const REGIONS: [(&str, usize, usize); 5] = [
    ("jaw line", 0, 17),
    ("brows", 17, 27),
    ("nose", 27, 36),
    ("eyes", 36, 48),
    ("mouth", 48, 68),
];

/// The label gap of detected against exact points, sample by sample.
pub fn label_gap(detected: &[Option<Vec<[f64; 2]>>], exact: &[Vec<[f64; 2]>]) -> LabelGap {
    let mut d = Vec::new();
    let mut sum_v = [0.0; 2];
    let mut region = [(0.0, 0usize); 5];
    let mut samples = 0;
    let mut missed = 0;
    for (det, ex) in detected.iter().zip(exact) {
        let Some(det) = det else {
            missed += 1;
            continue;
        };
        samples += 1;
        for (l, (p, q)) in det.iter().zip(ex).enumerate() {
            let v = [p[0] - q[0], p[1] - q[1]];
            let dist = v[0].hypot(v[1]);
            d.push(dist);
            sum_v[0] += v[0];
            sum_v[1] += v[1];
            if let Some(k) = REGIONS.iter().position(|r| l >= r.1 && l < r.2) {
                region[k].0 += dist;
                region[k].1 += 1;
            }
        }
    }
    let n = d.len().max(1) as f64;
    d.sort_by(f64::total_cmp);
    let q = |f: f64| {
        d.get(((d.len() as f64 - 1.0) * f).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    LabelGap {
        mean_px: d.iter().sum::<f64>() / n,
        p90_px: q(0.9),
        max_px: d.last().copied().unwrap_or(0.0),
        mean_vector_px: [sum_v[0] / n, sum_v[1] / n],
        regions: REGIONS
            .iter()
            .zip(region)
            .map(|(r, (s, c))| (r.0.to_string(), s / c.max(1) as f64))
            .collect(),
        samples,
        missed,
    }
}

/// The recorded detector points moved into the twin's exact space by the twin's own gap at the
/// same command (module docs); a point counts where the robot's frame and the twin's render both
/// gave it.
pub fn shift_targets(
    rec: &[Recorded],
    twin_detected: &[Option<Vec<[f64; 2]>>],
    twin_exact: &[Vec<[f64; 2]>],
) -> Vec<Recorded> {
    rec.iter()
        .zip(twin_detected.iter().zip(twin_exact))
        .map(|(r, (det, ex))| {
            let mut r = r.clone();
            for l in 0..r.px.len() {
                match (det.as_ref().and_then(|d| d.get(l)), ex.get(l)) {
                    (Some(d), Some(e)) if l < POINTS => {
                        r.px[l] = [r.px[l][0] - (d[0] - e[0]), r.px[l][1] - (d[1] - e[1])];
                    }
                    _ => r.visible[l] = false,
                }
            }
            r
        })
        .collect()
}

/// Mean distance (px) of the twin's detected points from the robot's, over the points visible in
/// both; `None` when no sample has both.
pub fn detector_error_px(rec: &[Recorded], twin_detected: &[Option<Vec<[f64; 2]>>]) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (r, det) in rec.iter().zip(twin_detected) {
        let Some(det) = det else { continue };
        for (l, p) in det.iter().enumerate() {
            if r.visible.get(l).copied().unwrap_or(false) && l < r.px.len() {
                sum += (p[0] - r.px[l][0]).hypot(p[1] - r.px[l][1]);
                n += 1;
            }
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(px: Vec<[f64; 2]>) -> Recorded {
        Recorded {
            index: 0,
            targets_si: [0.0; facetwin_mjcf::ACTUATOR_COUNT],
            visible: vec![true; px.len()],
            px,
            world_m: None,
            width_px: 100,
            height_px: 100,
        }
    }

    #[test]
    fn a_twin_whose_gap_equals_the_robots_lands_its_exact_points_on_the_robots_exact_points() {
        // Robot: exact points at x, the detector adds +2 px in x. Twin: exact at x + 1, the same
        // detector bias. The shifted target is robot detected − twin gap = robot exact.
        let robot_exact: Vec<[f64; 2]> = (0..POINTS).map(|l| [l as f64, 50.0]).collect();
        let robot_det: Vec<[f64; 2]> = robot_exact.iter().map(|p| [p[0] + 2.0, p[1]]).collect();
        let twin_exact: Vec<[f64; 2]> = robot_exact.iter().map(|p| [p[0] + 1.0, p[1]]).collect();
        let twin_det: Vec<[f64; 2]> = twin_exact.iter().map(|p| [p[0] + 2.0, p[1]]).collect();
        let mut r = rec(robot_det);
        r.px.extend([[1.0, 1.0]; 2]);
        r.visible.extend([true; 2]);
        let s = shift_targets(
            &[r],
            &[Some(twin_det.clone())],
            std::slice::from_ref(&twin_exact),
        );
        for (got, want) in s[0].px.iter().zip(&robot_exact) {
            assert!((got[0] - want[0]).abs() < 1e-12);
        }
        assert!(
            !s[0].visible[POINTS] && !s[0].visible[POINTS + 1],
            "the pupils have no detector point"
        );
        let g = label_gap(&[Some(twin_det)], &[twin_exact]);
        assert!((g.mean_px - 2.0).abs() < 1e-12 && (g.mean_vector_px[0] - 2.0).abs() < 1e-12);
        assert_eq!(g.regions.len(), 5);
    }

    #[test]
    fn a_render_without_a_face_drops_the_sample_from_the_fit_and_counts_as_missed() {
        let r = rec((0..POINTS).map(|l| [l as f64, 1.0]).collect());
        let s = shift_targets(std::slice::from_ref(&r), &[None], &[vec![[0.0; 2]; POINTS]]);
        assert!(s[0].visible.iter().all(|v| !v));
        assert_eq!(label_gap(&[None], &[vec![]]).missed, 1);
        assert_eq!(detector_error_px(&[r], &[None]), None);
    }
}
