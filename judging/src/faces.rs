//! A set of face pictures of known expression, read by the expression judge: how often the judge
//! names each picture's expression, with an interval that respects who the faces belong to.
//!
//! This is how `eval imitation` judges from outside: the human inputs (the judge's ceiling on those
//! faces) and the twin's imitations of them, each read by the same classifier of real photographs.
//!
//! - **Scaling first.** Pictures smaller than [`JUDGE_PX`] on their shorter side are scaled up,
//!   bilinearly, to that size before the detector and the judge see them. `fer`'s crop grows the
//!   face box by a fixed 10 px each side, a margin made for faces of a couple of hundred pixels: on
//!   a 50 px face it adds 40 % and the reading changes with the picture's size. The judge's 64 px
//!   input is coarser than either picture, so scaling up adds no detail; it only puts every
//!   picture on the scale the judge's crop was made for.
//! - **Finding the face.** dlib's detector finds the largest face.
//! - **Reading it.** [`Judge::judge_detected`] gives the mean over a 3×3 grid of crops, shifted by
//!   [`SHIFT_OF_WIDTH`] of the picture's width. That is 8 px at 448 px, as in
//!   [`crate::expressions`].
//! - **Where no face is found,** the picture counts as not recognised. It has a column of its own
//!   in the confusion matrix.
//! - **The interval** is a percentile bootstrap over clusters, one cluster per identity
//!   (morphology). The seven expressions of one head share that head's look, so they are not seven
//!   independent draws. A binomial interval over faces would be too narrow.

use facetwin_instruments::image::resize_linear;
use std::borrow::Cow;

use facetwin_instruments::{DetectedFace, Detector, EXPRESSIONS, FaceBox, Gray, Judge, RgbView};
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::error::{JudgingError, Result};

/// Shorter side, px, to which smaller pictures are scaled up before they are read.
pub const JUDGE_PX: u32 = 448;
/// Largest shift of the judge's crops, as a fraction of the picture's width (8 px at 448 px).
pub const SHIFT_OF_WIDTH: f64 = 8.0 / 448.0;
/// Bootstrap resamples of the identities.
pub const RESAMPLES: usize = 2000;

/// The detector and the judge, opened once.
pub struct FaceJudge {
    detector: Detector,
    judge: Judge,
}

impl FaceJudge {
    /// dlib's detector with its 68-point model from the system (see `facetwin-instruments`) and
    /// the embedded FER-2013 judge.
    pub fn open_default() -> Result<Self> {
        Ok(Self {
            detector: Detector::open_default()?,
            judge: Judge::embedded()?,
        })
    }

    /// The judge's probabilities (in [`EXPRESSIONS`] order) for the largest face of an RGB
    /// picture, or `None` where the detector finds no face.
    pub fn read(&self, width_px: u32, height_px: u32, rgb: &[u8]) -> Result<Option<[f32; 7]>> {
        let (w, h, pixels) = at_judge_scale(width_px, height_px, rgb)?;
        let view = RgbView::new(w, h, &pixels)?;
        let Some(face) = self.detector.detect(&view).into_iter().next() else {
            return Ok(None);
        };
        let shift_px = (SHIFT_OF_WIDTH * f64::from(w)).round() as i64;
        let gray = Gray::from_rgb(&view);
        Ok(Some(
            self.judge
                .judge_detected(&gray, &face, shift_px)?
                .probabilities,
        ))
    }

    /// The largest face the detector finds in an RGB picture (looked for at the judge's scale),
    /// its box and 68 landmarks in the picture's own pixels.
    pub fn detect(
        &self,
        width_px: u32,
        height_px: u32,
        rgb: &[u8],
    ) -> Result<Option<DetectedFace>> {
        let (w, h, pixels) = at_judge_scale(width_px, height_px, rgb)?;
        let Some(face) = self
            .detector
            .detect(&RgbView::new(w, h, &pixels)?)
            .into_iter()
            .next()
        else {
            return Ok(None);
        };
        let k = f64::from(width_px) / f64::from(w);
        let b = face.face_box;
        let at = |v: i64| (v as f64 * k).round() as i64;
        Ok(Some(DetectedFace {
            face_box: FaceBox {
                x: at(b.x),
                y: at(b.y),
                width: at(b.width).max(1),
                height: at(b.height).max(1),
            },
            points_px: face
                .points_px
                .iter()
                .map(|p| [p[0] * k, p[1] * k])
                .collect(),
        }))
    }
}

/// The picture scaled up to [`JUDGE_PX`] on its shorter side where it is smaller (see the module
/// docs), or as it is.
fn at_judge_scale(width_px: u32, height_px: u32, rgb: &[u8]) -> Result<(u32, u32, Cow<'_, [u8]>)> {
    RgbView::new(width_px, height_px, rgb)?;
    let short = width_px.min(height_px).max(1);
    if short >= JUDGE_PX {
        return Ok((width_px, height_px, Cow::Borrowed(rgb)));
    }
    let f = f64::from(JUDGE_PX) / f64::from(short);
    let (sw, sh) = (
        (f64::from(width_px) * f).round() as u32,
        (f64::from(height_px) * f).round() as u32,
    );
    Ok((
        sw,
        sh,
        Cow::Owned(upscale_rgb(width_px, height_px, rgb, sw, sh)),
    ))
}

/// Bilinear resize of each channel (OpenCV's `INTER_LINEAR`, as the judge's own crop resizes).
fn upscale_rgb(w: u32, h: u32, rgb: &[u8], dst_w: u32, dst_h: u32) -> Vec<u8> {
    let (w, h, dw, dh) = (w as usize, h as usize, dst_w as usize, dst_h as usize);
    let channels: Vec<Vec<u8>> = (0..3)
        .map(|c| resize_linear(|x, y| rgb[(y * w + x) * 3 + c], w, h, dw, dh))
        .collect();
    let mut out = Vec::with_capacity(dw * dh * 3);
    for i in 0..dw * dh {
        out.extend(channels.iter().map(|ch| ch[i]));
    }
    out
}

/// The class the judge names: the most probable one, `neutral` on ties (its last class).
pub fn top_class(p: &[f32; 7]) -> usize {
    let mut best = EXPRESSIONS.len() - 1;
    for (i, &v) in p.iter().enumerate() {
        if v > p[best] {
            best = i;
        }
    }
    best
}

/// How the judge read a set of faces of known expression.
#[derive(Clone, Debug, Serialize)]
pub struct JudgedSet {
    /// The judge's classes, the order of the confusion matrix's rows and first columns.
    pub labels: [&'static str; 7],
    pub faces: usize,
    /// Faces in which the detector found no face (counted as not recognised).
    pub without_face: usize,
    /// Share of faces whose top class is their own.
    pub accuracy: f64,
    /// 95 % percentile-bootstrap interval of the accuracy, resampling identities.
    pub accuracy_95: [f64; 2],
    /// Identities (clusters) the faces belong to.
    pub identities: usize,
    /// Rows: the face's true class; columns: the judge's top class, then a last column for "no
    /// face found".
    pub confusion: Vec<Vec<usize>>,
    /// Mean probability the judge gives each face's own class (0 where no face was found).
    pub mean_p_own: f64,
}

/// Scores the judge's readings of faces whose true classes (indices into [`EXPRESSIONS`]) and
/// identities are given. Same seed, same interval.
pub fn score(
    readings: &[Option<[f32; 7]>],
    truth: &[usize],
    identity: &[usize],
    seed: u64,
) -> Result<JudgedSet> {
    if readings.len() != truth.len() || readings.len() != identity.len() {
        return Err(JudgingError::BadOption {
            what: "readings, true classes and identities",
            expected: "one of each per face",
            got: format!(
                "{} readings, {} classes, {} identities",
                readings.len(),
                truth.len(),
                identity.len()
            ),
        });
    }
    if let Some(&bad) = truth.iter().find(|&&c| c >= EXPRESSIONS.len()) {
        return Err(JudgingError::BadOption {
            what: "true class",
            expected: "an index into the judge's 7 classes",
            got: bad.to_string(),
        });
    }
    let k = EXPRESSIONS.len();
    let mut confusion = vec![vec![0usize; k + 1]; k];
    let mut correct = vec![false; readings.len()];
    let mut p_own = 0.0;
    for (i, (r, &c)) in readings.iter().zip(truth).enumerate() {
        match r {
            Some(p) => {
                let t = top_class(p);
                confusion[c][t] += 1;
                correct[i] = t == c;
                p_own += f64::from(p[c]);
            }
            None => confusion[c][k] += 1,
        }
    }
    // Per identity: (correct, faces), in order of first appearance.
    let mut ids: Vec<usize> = Vec::new();
    let mut per: Vec<(usize, usize)> = Vec::new();
    for (&id, &ok) in identity.iter().zip(&correct) {
        let j = match ids.iter().position(|&x| x == id) {
            Some(j) => j,
            None => {
                ids.push(id);
                per.push((0, 0));
                per.len() - 1
            }
        };
        per[j].0 += usize::from(ok);
        per[j].1 += 1;
    }
    let n = readings.len();
    let hits = correct.iter().filter(|&&c| c).count();
    Ok(JudgedSet {
        labels: EXPRESSIONS,
        faces: n,
        without_face: readings.iter().filter(|r| r.is_none()).count(),
        accuracy: hits as f64 / n.max(1) as f64,
        accuracy_95: cluster_bootstrap_95(&per, seed),
        identities: per.len(),
        confusion,
        mean_p_own: p_own / n.max(1) as f64,
    })
}

/// 95 % percentile interval of the pooled share `Σ correct / Σ faces` over [`RESAMPLES`] draws
/// of the clusters with replacement.
fn cluster_bootstrap_95(per: &[(usize, usize)], seed: u64) -> [f64; 2] {
    if per.is_empty() {
        return [0.0, 1.0];
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut shares: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            let (mut c, mut t) = (0usize, 0usize);
            for _ in 0..per.len() {
                let (ci, ti) = per[rng.random_range(0..per.len())];
                c += ci;
                t += ti;
            }
            c as f64 / t.max(1) as f64
        })
        .collect();
    shares.sort_by(f64::total_cmp);
    let at = |q: f64| shares[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    [at(0.025), at(0.975)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sure(class: usize) -> Option<[f32; 7]> {
        let mut p = [0.0; 7];
        p[class] = 1.0;
        Some(p)
    }

    #[test]
    fn accuracy_confusion_and_missing_faces_are_counted_per_true_class() {
        // happy (3) read as happy, happy read as neutral, sad (4) with no face found.
        let r = vec![sure(3), sure(6), None];
        let s = score(&r, &[3, 3, 4], &[0, 0, 1], 1).unwrap();
        assert_eq!(s.faces, 3);
        assert_eq!(s.without_face, 1);
        assert!((s.accuracy - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.confusion[3][3], 1);
        assert_eq!(s.confusion[3][6], 1);
        assert_eq!(s.confusion[4][7], 1, "no face has its own column");
        assert_eq!(s.identities, 2);
        assert!((s.mean_p_own - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_interval_resamples_identities_not_faces() {
        // 10 identities of 7 faces: 5 identities all right, 5 all wrong. Faces as independent
        // draws would give a binomial interval of about ±12 %; identities as clusters give about
        // ±30 %, since the 70 faces carry only 10 independent outcomes.
        let mut r = Vec::new();
        let (mut truth, mut id) = (Vec::new(), Vec::new());
        for m in 0..10 {
            for c in 0..7 {
                r.push(if m < 5 { sure(c) } else { sure((c + 1) % 7) });
                truth.push(c);
                id.push(m);
            }
        }
        let s = score(&r, &truth, &id, 7).unwrap();
        assert!((s.accuracy - 0.5).abs() < 1e-12);
        let width = s.accuracy_95[1] - s.accuracy_95[0];
        assert!(width > 0.45 && width < 0.75, "{:?}", s.accuracy_95);
        assert!(s.accuracy_95[0] <= 0.5 && s.accuracy_95[1] >= 0.5);
        // Same seed, same interval.
        assert_eq!(
            score(&r, &truth, &id, 7).unwrap().accuracy_95,
            s.accuracy_95
        );
        // Every identity the same: no spread at all.
        let all = score(
            &vec![sure(2); 14],
            &[2; 14],
            &[0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1],
            3,
        )
        .unwrap();
        assert_eq!(all.accuracy_95, [1.0, 1.0]);
    }

    #[test]
    fn mismatched_lengths_and_unknown_classes_are_refused() {
        assert!(score(&[sure(1)], &[1, 2], &[0], 0).is_err());
        assert!(score(&[sure(1)], &[9], &[0], 0).is_err());
    }

    #[test]
    fn scaling_up_keeps_a_flat_picture_flat_and_its_size_as_asked() {
        let rgb: Vec<u8> = (0..4 * 2).flat_map(|_| [10u8, 200, 30]).collect();
        let up = upscale_rgb(4, 2, &rgb, 12, 6);
        assert_eq!(up.len(), 12 * 6 * 3);
        assert!(up.chunks_exact(3).all(|p| p == [10, 200, 30]));
    }

    #[test]
    fn ties_go_to_neutral() {
        assert_eq!(top_class(&[0.0; 7]), 6);
        assert_eq!(top_class(&[0.5, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0]), 0);
    }
}
