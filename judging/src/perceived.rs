//! `eval perceived`: does a landmark detector trained on real people see each facial actuator move?
//!
//! For every facial actuator alone at full command (the rest at neutral): the detector's landmarks
//! of its region (see [`crate::regions`]) against those of the neutral face, in inter-ocular distances
//! (outer eye corners 36-45 at neutral). The noise floor is what the detector reports for changes
//! that should not move the region: a small gaze change and a small upper-lid change; the region's
//! floor is the largest motion any of them gives it. An actuator is *perceived* when its region
//! moves by at least [`PerceivedOptions::threshold`] times its floor.
//!
//! Beside the detector's reading, the skin's own motion from the twin: the largest in-plane motion of
//! a render-skin vertex (perpendicular to the camera axis, mm), the largest 3D one, and the skin area
//! (cm²) moving more than a quarter of the peak, which says how broad a pull is.
//!
//! The motion statistic is the largest displacement over the region's points, for actuators and
//! noise alike: one moving point is a visible change, and the floor is then the detector's worst
//! jitter.

use facetwin_instruments::Detector;
use facetwin_mjcf::actuators::{ACTUATORS, FACIAL_COUNT, Side, actuator_by_name, neutral_command};
use facetwin_mjcf::vec3;
use facetwin_sim::FaceSim;
use serde::Serialize;

use crate::error::{JudgingError, Result};
use crate::observe::{Look, look_with_box_shifts};
use crate::regions::region_landmarks;

/// What the evaluation renders and how it decides.
#[derive(Clone, Debug, Serialize)]
pub struct PerceivedOptions {
    /// Side of the square robot-camera render, px.
    pub size_px: u32,
    /// Gaze change of the floor, in normalised command of `eyes_pan` and `eyes_tilt` (each way).
    pub gaze_step: f64,
    /// Upper-lid change of the floor, in normalised command of `upper_lids`.
    pub lid_step: f64,
    /// Perceived when region motion ≥ threshold × floor.
    pub threshold: f64,
    /// Each reading's points are the mean over the detector's box shifted by this much (px) on
    /// a 3×3 grid, which dithers away dlib's whole-pixel output; 0 reads one box (the instrument
    /// of record: every count in `docs/` is read so unless it says otherwise).
    pub box_shift_px: u32,
}

impl Default for PerceivedOptions {
    fn default() -> Self {
        Self {
            size_px: 448,
            gaze_step: 0.05,
            lid_step: 0.1,
            threshold: 2.0,
            box_shift_px: 0,
        }
    }
}

/// One of the floor's small changes and the largest motion it gives any landmark.
#[derive(Clone, Debug, Serialize)]
pub struct FloorChange {
    pub change: String,
    pub largest_motion_iod: f64,
}

/// One facial actuator at full command.
#[derive(Clone, Debug, Serialize)]
pub struct ActuatorMotion {
    pub actuator: String,
    pub side: Side,
    /// Which landmarks were read (see `regions`).
    pub region: String,
    /// False when the detector lost the face at this command (then nothing was perceived).
    pub face_found: bool,
    /// Largest detected motion of the region's landmarks, in inter-ocular distances.
    pub detected_motion_iod: f64,
    /// The region's floor, in inter-ocular distances.
    pub floor_iod: f64,
    pub ratio: f64,
    pub perceived: bool,
    /// The twin's skin: largest in-plane motion of a render vertex, mm.
    pub skin_in_plane_mm: f64,
    /// The twin's skin: largest 3D motion of a render vertex, mm.
    pub skin_peak_mm: f64,
    /// Skin area moving more than 25 % of the peak, cm².
    pub moving_area_cm2: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct PerceivedReport {
    pub options: PerceivedOptions,
    /// Inter-ocular distance (outer eye corners) of the neutral face, px.
    pub iod_px: f64,
    pub floor_changes: Vec<FloorChange>,
    pub actuators: Vec<ActuatorMotion>,
    pub perceived: usize,
    pub facial: usize,
}

/// What the caller may want to draw: the neutral look and each actuator's look, in report order.
pub struct PerceivedLooks {
    pub neutral: Look,
    pub actuators: Vec<Look>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Largest motion of the given landmarks between two detections, px.
fn largest_motion(a: &[[f64; 2]], b: &[[f64; 2]], idx: &[usize]) -> f64 {
    idx.iter().map(|&i| dist(a[i], b[i])).fold(0.0, f64::max)
}

/// The skin's largest in-plane and 3D motion (mm) and the area moving over a quarter of the peak (cm²).
fn skin_motion(rest: &Look, moved: &Look, faces: &[[usize; 3]]) -> (f64, f64, f64) {
    let r = rest.camera.world_from_camera_rot;
    let (ax, ay) = ([r[0], r[3], r[6]], [r[1], r[4], r[7]]);
    let disp: Vec<[f64; 3]> = rest
        .skin_m
        .iter()
        .zip(&moved.skin_m)
        .map(|(a, b)| vec3::sub(*b, *a))
        .collect();
    let norm: Vec<f64> = disp.iter().map(|d| vec3::norm(*d)).collect();
    let in_plane = disp
        .iter()
        .map(|&d| (vec3::dot(d, ax).powi(2) + vec3::dot(d, ay).powi(2)).sqrt())
        .fold(0.0, f64::max);
    let peak = norm.iter().copied().fold(0.0, f64::max);
    let mut area_m2 = 0.0;
    if peak > 0.0 {
        for f in faces {
            if f.iter().all(|&i| norm[i] > 0.25 * peak) {
                let [a, b, c] = f.map(|i| rest.skin_m[i]);
                area_m2 += vec3::triangle_area(a, b, c);
            }
        }
    }
    (in_plane * 1e3, peak * 1e3, area_m2 * 1e4)
}

fn with(name: &str, value: f64) -> [f64; facetwin_mjcf::actuators::ACTUATOR_COUNT] {
    let mut a = neutral_command();
    if let Some(s) = actuator_by_name(name) {
        a[s.index] = value.clamp(0.0, 1.0);
    }
    a
}

/// Runs the evaluation on the loaded twin.
pub fn evaluate(
    sim: &mut FaceSim,
    detector: &Detector,
    opts: &PerceivedOptions,
    mut progress: impl FnMut(&str),
) -> Result<(PerceivedReport, PerceivedLooks)> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(opts.threshold) && positive(opts.gaze_step) && positive(opts.lid_step)) {
        return Err(JudgingError::BadOption {
            what: "threshold, gaze step and lid step",
            expected: "positive numbers",
            got: format!("{}, {}, {}", opts.threshold, opts.gaze_step, opts.lid_step),
        });
    }
    let size = opts.size_px;
    let shift = opts.box_shift_px;
    let neutral = look_with_box_shifts(sim, detector, &neutral_command(), size, "neutral", shift)?;
    let n0 = neutral
        .face
        .as_ref()
        .ok_or(JudgingError::NoFace {
            what: "neutral".into(),
            size_px: size,
        })?
        .points_px
        .clone();
    let iod = dist(n0[36], n0[45]);
    let neutral_cmd = neutral_command();
    let home = |name: &str| actuator_by_name(name).map_or(0.0, |s| neutral_cmd[s.index]);
    let (pan, tilt, lid) = (home("eyes_pan"), home("eyes_tilt"), home("upper_lids"));
    let changes = [
        ("eyes_pan", pan + opts.gaze_step),
        ("eyes_pan", pan - opts.gaze_step),
        ("eyes_tilt", tilt + opts.gaze_step),
        ("eyes_tilt", tilt - opts.gaze_step),
        ("upper_lids", lid + opts.lid_step),
    ];
    let mut floor_looks = Vec::new();
    let mut floor_changes = Vec::new();
    for (name, v) in changes {
        let what = format!("{name}={v:.3}");
        progress(&what);
        let l = look_with_box_shifts(sim, detector, &with(name, v), size, &what, shift)?;
        let p = l.face.as_ref().ok_or(JudgingError::NoFace {
            what: what.clone(),
            size_px: size,
        })?;
        let all: Vec<usize> = (0..68).collect();
        floor_changes.push(FloorChange {
            change: what,
            largest_motion_iod: largest_motion(&n0, &p.points_px, &all) / iod,
        });
        floor_looks.push(p.points_px.clone());
    }
    let faces = sim.skin_faces().to_vec();
    let mut actuators = Vec::new();
    let mut looks = Vec::new();
    for a in &ACTUATORS[..FACIAL_COUNT] {
        progress(a.name);
        let l = look_with_box_shifts(sim, detector, &with(a.name, 1.0), size, a.name, shift)?;
        let (region, idx) = region_landmarks(a);
        let floor_px = floor_looks
            .iter()
            .map(|p| largest_motion(&n0, p, &idx))
            .fold(0.0, f64::max);
        let (motion_px, found) = match &l.face {
            Some(f) => (largest_motion(&n0, &f.points_px, &idx), true),
            None => (0.0, false),
        };
        let floor = floor_px / iod;
        let motion = motion_px / iod;
        let ratio = if floor > 0.0 {
            motion / floor
        } else {
            f64::INFINITY
        };
        let (in_plane, peak, area) = skin_motion(&neutral, &l, &faces);
        actuators.push(ActuatorMotion {
            actuator: a.name.to_string(),
            side: a.side,
            region: region.to_string(),
            face_found: found,
            detected_motion_iod: motion,
            floor_iod: floor,
            ratio,
            perceived: found && ratio >= opts.threshold,
            skin_in_plane_mm: in_plane,
            skin_peak_mm: peak,
            moving_area_cm2: area,
        });
        looks.push(l);
    }
    let perceived = actuators.iter().filter(|a| a.perceived).count();
    Ok((
        PerceivedReport {
            options: opts.clone(),
            iod_px: iod,
            floor_changes,
            facial: actuators.len(),
            actuators,
            perceived,
        },
        PerceivedLooks {
            neutral,
            actuators: looks,
        },
    ))
}
