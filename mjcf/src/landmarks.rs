//! The 68-point iBUG landmark scheme (plus 2 pupils) placed on the face.
//!
//! Points 0-67 follow the iBUG 300-W numbering (0-16 jaw line from the subject's right to left,
//! 17-26 brows, 27-35 nose, 36-47 eyes, 48-59 outer lips, 60-67 inner lips), so they compare
//! with any 68-point detector run on a real image. "Right" is the subject's (robot's) right,
//! i.e. `y < 0`, which is the left of a camera image. Each skin landmark is a barycentric point
//! on the render mesh, fixed for the mesh; the pupils (68 right, 69 left) sit on the eyeballs.

use serde::{Deserialize, Serialize};

use crate::description::FaceShape;
use crate::face::{FaceMesh, SlitSide};

/// Number of landmarks: 68 iBUG points plus two pupils.
pub const LANDMARK_COUNT: usize = 70;
/// Index of the right pupil (the left one follows).
pub const PUPIL_RIGHT: usize = 68;

/// Where a landmark lives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "on", rename_all = "snake_case")]
pub enum LandmarkAnchor {
    /// A barycentric point on the skin's render mesh: face (triangle) index and weights.
    Skin { face: usize, weights: [f64; 3] },
    /// A point fixed to a body, in the body's frame.
    Body { body: String, pos_m: [f64; 3] },
}

/// One landmark of the scheme.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    pub index: usize,
    pub name: String,
    #[serde(flatten)]
    pub anchor: LandmarkAnchor,
}

/// The landmark file written beside the MJCF (`<model>.landmarks.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkSet {
    pub scheme: String,
    /// Name of the MuJoCo skin the faces refer to.
    pub skin: String,
    pub landmarks: Vec<Landmark>,
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Parameter points `(u, v, slit side, name)` of the 68 skin landmarks.
pub fn landmark_params(s: &FaceShape) -> Vec<([f64; 2], SlitSide, String)> {
    let mut out = Vec::with_capacity(68);
    let v0 = 0.5 * (s.top_m + s.chin_m);
    let b = 0.5 * (s.top_m - s.chin_m);
    // Jaw line: angles 190°..350° around the outline centre, inset from the border.
    for k in 0..17 {
        let ang = (190.0 + 10.0 * k as f64).to_radians();
        let dir = [ang.cos(), ang.sin()];
        // Find the outline along this ray, then step 6 % inside.
        let mut lo = 0.0;
        let mut hi = 1.5 * b.max(s.half_width_m);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if s.outline_level(dir[0] * mid, v0 + dir[1] * mid) < 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let r = lo * 0.9;
        out.push((
            [dir[0] * r, v0 + dir[1] * r],
            SlitSide::None,
            format!("jaw_{k}"),
        ));
    }
    let [ecu, ecv] = s.eye_centre_m;
    let [eau, eav] = s.eye_half_axes_m;
    // Brows: five points each, outer to inner on the right, inner to outer on the left.
    let brow = |t: f64| {
        let u = lerp(ecu + eau * 1.25, ecu - eau * 1.3, t);
        let arch = 0.004 * (1.0 - (2.0 * t - 1.2).powi(2)).max(0.0);
        (u, ecv + eav + 0.011 + arch)
    };
    for i in 0..5 {
        let (u, v) = brow(i as f64 / 4.0);
        out.push(([-u, v], SlitSide::None, format!("brow_right_{i}")));
    }
    for i in 0..5 {
        let (u, v) = brow(1.0 - i as f64 / 4.0);
        out.push(([u, v], SlitSide::None, format!("brow_left_{i}")));
    }
    // Nose bridge (27-30) and base (31-35).
    for i in 0..4 {
        let v = lerp(ecv, s.nose_tip_v_m, i as f64 / 3.0);
        out.push(([0.0, v], SlitSide::None, format!("nose_bridge_{i}")));
    }
    let base_v = s.nose_tip_v_m - 0.009;
    for (i, u) in [-0.012f64, -0.006, 0.0, 0.006, 0.012].iter().enumerate() {
        let lift = if u.abs() > 0.01 { 0.002 } else { 0.0 };
        out.push((
            [*u, base_v + lift],
            SlitSide::None,
            format!("nose_base_{i}"),
        ));
    }
    // Eyes: on the rim of the opening, 6 points each in iBUG order.
    let rim = |ang_deg: f64, side: f64| {
        let a = ang_deg.to_radians();
        let scale = 1.12;
        let u = ecu + eau * scale * a.cos();
        let v = ecv + eav * scale * a.sin();
        [side * u, v]
    };
    // Right eye (y < 0): outer corner (36) is at the most negative y.
    for (i, ang) in [0.0, 60.0, 120.0, 180.0, 240.0, 300.0].iter().enumerate() {
        // For the right eye, angle 0 = outer (towards -y): mirror the left-eye angles.
        out.push((rim(*ang, -1.0), SlitSide::None, format!("eye_right_{i}")));
    }
    for (i, ang) in [180.0, 120.0, 60.0, 0.0, 300.0, 240.0].iter().enumerate() {
        out.push((rim(*ang, 1.0), SlitSide::None, format!("eye_left_{i}")));
    }
    // Outer lips 48-59, from the right corner over the upper lip to the left corner and back.
    let w = s.mouth_half_width_m;
    let mv = s.mouth_v_m;
    out.push(([-w, mv], SlitSide::None, "lip_outer_0".into()));
    for (i, (t, h)) in [
        (-0.6, 0.008),
        (-0.25, 0.010),
        (0.0, 0.009),
        (0.25, 0.010),
        (0.6, 0.008),
    ]
    .iter()
    .enumerate()
    {
        out.push((
            [t * w, mv + h],
            SlitSide::None,
            format!("lip_outer_{}", i + 1),
        ));
    }
    out.push(([w, mv], SlitSide::None, "lip_outer_6".into()));
    for (i, t) in [0.6, 0.3, 0.0, -0.3, -0.6].iter().enumerate() {
        out.push((
            [t * w, mv - 0.010],
            SlitSide::None,
            format!("lip_outer_{}", i + 7),
        ));
    }
    // Inner lips 60-67, on the two edges of the slit.
    out.push(([-w * 0.92, mv], SlitSide::None, "lip_inner_0".into()));
    for (i, t) in [-0.45, 0.0, 0.45].iter().enumerate() {
        out.push(([t * w, mv], SlitSide::Upper, format!("lip_inner_{}", i + 1)));
    }
    out.push(([w * 0.92, mv], SlitSide::None, "lip_inner_4".into()));
    for (i, t) in [0.45, 0.0, -0.45].iter().enumerate() {
        out.push(([t * w, mv], SlitSide::Lower, format!("lip_inner_{}", i + 5)));
    }
    out
}

/// Builds the landmark set for a render mesh. `eye_front` is the pupil position in each eye body.
pub fn landmark_set(
    shape: &FaceShape,
    render: &FaceMesh,
    skin_name: &str,
    eye_front_m: [f64; 3],
) -> LandmarkSet {
    let mut landmarks: Vec<Landmark> = landmark_params(shape)
        .into_iter()
        .enumerate()
        .map(|(index, (uv, side, name))| {
            let p = render.locate(uv, side);
            let weights = p.weights.map(|w| (w * 1e6).round() / 1e6);
            Landmark {
                index,
                name,
                anchor: LandmarkAnchor::Skin {
                    face: p.tri,
                    weights,
                },
            }
        })
        .collect();
    for (index, (body, name)) in [("eye_r", "pupil_right"), ("eye_l", "pupil_left")]
        .iter()
        .enumerate()
    {
        landmarks.push(Landmark {
            index: PUPIL_RIGHT + index,
            name: (*name).into(),
            anchor: LandmarkAnchor::Body {
                body: (*body).into(),
                pos_m: eye_front_m,
            },
        });
    }
    LandmarkSet {
        scheme: "ibug68+pupils".into(),
        skin: skin_name.into(),
        landmarks,
    }
}

/// Index of the iBUG mirror partner of each of the 70 landmarks.
pub fn mirror_index(i: usize) -> usize {
    const JAW: [usize; 17] = [16, 15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0];
    match i {
        0..=16 => JAW[i],
        17..=26 => 26 - (i - 17),
        27..=30 => i,
        31..=35 => 35 - (i - 31),
        36..=41 => [45, 44, 43, 42, 47, 46][i - 36],
        42..=47 => [39, 38, 37, 36, 41, 40][i - 42],
        48..=54 => 54 - (i - 48),
        55..=59 => 59 - (i - 55) + 0, // 55<->59, 56<->58, 57
        60..=64 => 64 - (i - 60),
        65..=67 => 67 - (i - 65),
        68 => 69,
        69 => 68,
        _ => i,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::description::Description;

    #[test]
    fn params_are_mirror_symmetric_in_ibug_order() {
        let d = Description::embedded();
        let p = landmark_params(&d.face);
        assert_eq!(p.len(), 68);
        for i in 0..68 {
            let j = mirror_index(i);
            assert_eq!(mirror_index(j), i);
            assert!(
                (p[i].0[0] + p[j].0[0]).abs() < 1e-9,
                "{i} {:?} vs {j} {:?}",
                p[i].0,
                p[j].0
            );
            assert!((p[i].0[1] - p[j].0[1]).abs() < 1e-9, "{i} vs {j}");
        }
        // Subject's right (point 0) is at negative y.
        assert!(p[0].0[0] < 0.0 && p[16].0[0] > 0.0 && p[8].0[0].abs() < 1e-9);
    }
}
