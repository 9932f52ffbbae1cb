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

/// Inset of the jaw-line points from the outline (they must lie on the skin).
const JAW_INSET_M: f64 = 0.003;
/// Inset of the eye points from the lid margins onto the skin.
const MARGIN_INSET: f64 = 1.03;

/// Parameter points `(u, v, slit side, name)` of the 68 skin landmarks.
///
/// Each point is placed on the feature it names, from the same curves the skin and its texture
/// are made of: the jaw line on the outline (from the cheekbone level round the chin), the brows
/// on the brow centre line, the eyes on the lid margins and canthi of the fissure, the outer lips
/// on the vermilion border, the inner lips on the slit.
pub fn landmark_params(s: &FaceShape) -> Vec<([f64; 2], SlitSide, String)> {
    let mut out = Vec::with_capacity(68);
    // Jaw line 0-16: equal arc lengths along the outline from the level of the lower lid (0, the
    // subject's right) round the chin (8) to the left; each point just inside the outline.
    let v_top = s.fissure_centre()[1] - s.eye_half_axes_m[1] - 0.004;
    let n = 400;
    let path: Vec<[f64; 2]> = (0..=n)
        .map(|i| {
            // From v_top down the right side to the chin bottom.
            let v = lerp(v_top, s.chin_m + 1e-6, i as f64 / n as f64);
            [-s.outline_half_width(v), v]
        })
        .collect();
    let mut arc = vec![0.0];
    for w in path.windows(2) {
        let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        arc.push(arc[arc.len() - 1] + d);
    }
    let total = arc[n];
    let on_outline = |target: f64| -> [f64; 2] {
        let k = arc.partition_point(|&a| a < target).clamp(1, n);
        let t = (target - arc[k - 1]) / (arc[k] - arc[k - 1]).max(1e-12);
        let p = [
            lerp(path[k - 1][0], path[k][0], t),
            lerp(path[k - 1][1], path[k][1], t),
        ];
        // Inward normal of the outline (toward +u on the right side).
        let (a, b) = (path[k - 1], path[k]);
        let (tu, tv) = (b[0] - a[0], b[1] - a[1]);
        let len = (tu * tu + tv * tv).sqrt().max(1e-12);
        [
            p[0] + JAW_INSET_M * (-tv / len),
            p[1] + JAW_INSET_M * (tu / len),
        ]
    };
    let right: Vec<[f64; 2]> = (0..=8)
        .map(|k| on_outline(total * k as f64 / 8.0))
        .collect();
    for k in 0..17 {
        let p = if k <= 8 {
            right[k]
        } else {
            let q = right[16 - k];
            [-q[0], q[1]]
        };
        let p = if k == 8 { [0.0, p[1]] } else { p };
        out.push((p, SlitSide::None, format!("jaw_{k}")));
    }
    // Brows: five points each on the brow centre line, outer to inner on the right, inner to
    // outer on the left.
    let (inner, outer) = s.brow_span();
    let brow = |t: f64| {
        let a = lerp(outer - 0.001, inner + 0.001, t);
        (a, s.brow_centre_v(a).unwrap_or(s.eye_centre_m[1] + 0.016))
    };
    for i in 0..5 {
        let (u, v) = brow(i as f64 / 4.0);
        out.push(([-u, v], SlitSide::None, format!("brow_right_{i}")));
    }
    for i in 0..5 {
        let (u, v) = brow(1.0 - i as f64 / 4.0);
        out.push(([u, v], SlitSide::None, format!("brow_left_{i}")));
    }
    // Nose bridge (27-30, nasion to pronasale) and base (31-35, alar base to subnasale).
    let nasion = nasion_v(s);
    for i in 0..4 {
        let v = lerp(nasion, s.nose_tip_v_m, i as f64 / 3.0);
        out.push(([0.0, v], SlitSide::None, format!("nose_bridge_{i}")));
    }
    let sn = subnasale_v(s);
    for (i, u) in [-0.0105f64, -0.0055, 0.0, 0.0055, 0.0105]
        .iter()
        .enumerate()
    {
        let lift = 0.0025 * (u.abs() / 0.0105).powi(2);
        out.push(([*u, sn + lift], SlitSide::None, format!("nose_base_{i}")));
    }
    // Eyes: the canthi and two points on each lid margin (a third and two thirds of the way),
    // just outside the opening so they lie on the skin. iBUG order: outer canthus, upper lid
    // outer, upper lid inner, inner canthus, lower lid inner, lower lid outer.
    let margin = |t: f64, upper: bool, sign: f64| -> [f64; 2] {
        let [cu, cv] = s.fissure_centre();
        let p = s.lid_margin(t, upper, sign);
        let c = [sign * cu, cv];
        [
            c[0] + MARGIN_INSET * (p[0] - c[0]),
            c[1] + MARGIN_INSET * (p[1] - c[1]),
        ]
    };
    let eye = [
        (1.0, true),
        (1.0 / 3.0, true),
        (-1.0 / 3.0, true),
        (-1.0, true),
        (-1.0 / 3.0, false),
        (1.0 / 3.0, false),
    ];
    for (i, &(t, upper)) in eye.iter().enumerate() {
        out.push((
            margin(t, upper, -1.0),
            SlitSide::None,
            format!("eye_right_{i}"),
        ));
    }
    // The left eye from its inner canthus: iBUG 42 mirrors 39, 43 mirrors 38, and so on.
    for (i, &k) in [3usize, 2, 1, 0, 5, 4].iter().enumerate() {
        let (t, upper) = eye[k];
        out.push((
            margin(t, upper, 1.0),
            SlitSide::None,
            format!("eye_left_{i}"),
        ));
    }
    // Outer lips 48-59 on the vermilion border, from the right corner over the upper lip to the
    // left corner and back under the lower lip.
    let w = s.mouth_half_width_m;
    let mv = s.mouth_v_m;
    out.push(([-w, mv], SlitSide::None, "lip_outer_0".into()));
    for (i, t) in [-0.62, -0.2, 0.0, 0.2, 0.62].iter().enumerate() {
        let u = t * w;
        out.push((
            [u, s.vermilion_upper_v(u)],
            SlitSide::None,
            format!("lip_outer_{}", i + 1),
        ));
    }
    out.push(([w, mv], SlitSide::None, "lip_outer_6".into()));
    for (i, t) in [0.62, 0.3, 0.0, -0.3, -0.62].iter().enumerate() {
        let u = t * w;
        out.push((
            [u, s.vermilion_lower_v(u)],
            SlitSide::None,
            format!("lip_outer_{}", i + 7),
        ));
    }
    // Inner lips 60-67, on the two edges of the slit.
    // The inner corners lie on the slit line itself, where a point belongs to both lips: both
    // are taken on the upper lip, so that left and right are located alike (on `None` the
    // triangle found depended on a tie, and the corners moved 0.6 mm differently).
    out.push(([-w * 0.92, mv], SlitSide::Upper, "lip_inner_0".into()));
    for (i, t) in [-0.45, 0.0, 0.45].iter().enumerate() {
        out.push(([t * w, mv], SlitSide::Upper, format!("lip_inner_{}", i + 1)));
    }
    out.push(([w * 0.92, mv], SlitSide::Upper, "lip_inner_4".into()));
    for (i, t) in [0.45, 0.0, -0.45].iter().enumerate() {
        out.push(([t * w, mv], SlitSide::Lower, format!("lip_inner_{}", i + 5)));
    }
    out
}

/// Height of the soft-tissue nasion: the deepest midline point between the glabella (the most
/// prominent point between the brows) and the nose.
pub fn nasion_v(s: &FaceShape) -> f64 {
    let ecv = s.eye_centre_m[1];
    let samples = |lo: f64, hi: f64| (0..=300).map(move |i| lerp(lo, hi, f64::from(i) / 300.0));
    let glabella = samples(ecv + 0.005, ecv + 0.03)
        .max_by(|&a, &b| s.depth(0.0, a).total_cmp(&s.depth(0.0, b)))
        .unwrap_or(ecv + 0.02);
    samples(ecv - 0.005, glabella)
        .min_by(|&a, &b| s.depth(0.0, a).total_cmp(&s.depth(0.0, b)))
        .unwrap_or(ecv)
}

/// Height of the subnasale: the deepest point of the nasolabial angle (the midline profile's
/// sharpest concave bend between the nose tip and the mouth).
pub fn subnasale_v(s: &FaceShape) -> f64 {
    let (lo, hi) = (s.mouth_v_m + 0.006, s.nose_tip_v_m - 0.002);
    let h = 0.0005;
    let bend = |v: f64| s.depth(0.0, v + h) - 2.0 * s.depth(0.0, v) + s.depth(0.0, v - h);
    (0..=300)
        .map(|i| lerp(lo, hi, i as f64 / 300.0))
        .max_by(|&a, &b| bend(a).total_cmp(&bend(b)))
        .unwrap_or(s.nose_tip_v_m)
}

/// Half width of the nose at the alae: the outer flank of the wing, where the wing's profile
/// falls fastest (the crease the eye reads as the side of the nose), at the wing's height.
pub fn alare_half_width(s: &FaceShape) -> f64 {
    let v = s.nose_tip_v_m - 0.006;
    let h = 0.0002;
    let slope = |a: f64| (s.depth(a + h, v) - s.depth(a - h, v)) / (2.0 * h);
    (0..=300)
        .map(|i| lerp(0.008, 0.03, i as f64 / 300.0))
        .min_by(|&a, &b| slope(a).total_cmp(&slope(b)))
        .unwrap_or(0.015)
}

/// One anthropometric measure: the model's value beside an adult norm.
#[derive(Clone, Debug, PartialEq)]
pub struct Measure {
    /// Farkas' landmark pair, e.g. `"en-en"`.
    pub pair: &'static str,
    pub name: &'static str,
    /// The adult norm the face is built to (mm): male mean, with the female mean for reference.
    pub target_male_mm: f64,
    pub target_female_mm: f64,
    /// The model's value (mm), from its rest geometry.
    pub model_mm: f64,
}

impl Measure {
    /// Relative deviation of the model from the male norm.
    pub fn deviation(&self) -> f64 {
        self.model_mm / self.target_male_mm - 1.0
    }
}

/// The face's proportions against adult anthropometric norms (after Farkas, *Anthropometry of
/// the Head and Face*, 1994: approximate means of North American adults). The face is built to
/// the male means. Distances are straight lines between the points on the rest skin (as a
/// caliper measures them), the widths between mirror points; the points are those the features
/// are made of: zygion and gonion on the outline, the canthi at the fissure's corners, alare on
/// the nose wings' flank, cheilion at the mouth corners, nasion, subnasale and gnathion on the
/// midline (see [`nasion_v`], [`subnasale_v`], [`alare_half_width`]).
pub fn anthropometry(s: &FaceShape) -> Vec<Measure> {
    let p = |u: f64, v: f64| s.lift(u, v, SlitSide::None);
    let d = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * 1e3
    };
    let zy = (0..=400)
        .map(|i| lerp(s.chin_m, s.top_m, f64::from(i) / 400.0))
        .map(|v| s.outline_half_width(v))
        .fold(0.0, f64::max);
    let go = s.outline_half_width(s.jaw_angle_v_m);
    let [cu, cv] = s.fissure_centre();
    let au = s.eye_half_axes_m[0];
    let (en, ex) = (cu - au, cu + au);
    let n = p(0.0, nasion_v(s));
    let sn = p(0.0, subnasale_v(s));
    // Gnathion: the lowest point of the chin, where the mask's outline turns under the jaw.
    let gn = p(0.0, s.chin_m);
    let w = s.mouth_half_width_m;
    let measure = |pair, name, m: f64, f: f64, model: f64| Measure {
        pair,
        name,
        target_male_mm: m,
        target_female_mm: f,
        model_mm: model,
    };
    vec![
        measure("zy-zy", "face width (bizygomatic)", 137.0, 130.0, 2e3 * zy),
        measure("go-go", "jaw width (bigonial)", 97.0, 91.0, 2e3 * go),
        measure("n-gn", "morphological face height", 121.0, 112.0, d(n, gn)),
        measure("n-sn", "nose height", 53.0, 50.0, d(n, sn)),
        measure("sn-gn", "lower face height", 71.0, 65.0, d(sn, gn)),
        measure(
            "en-en",
            "intercanthal width",
            33.0,
            31.5,
            d(p(-en, cv), p(en, cv)),
        ),
        measure(
            "ex-ex",
            "biocular width",
            91.0,
            88.0,
            d(p(-ex, cv), p(ex, cv)),
        ),
        measure(
            "ex-en",
            "palpebral fissure length",
            30.0,
            29.0,
            d(p(en, cv), p(ex, cv)),
        ),
        measure("al-al", "nose width", 35.0, 31.0, 2e3 * alare_half_width(s)),
        measure(
            "ch-ch",
            "mouth width",
            53.0,
            50.0,
            d(p(-w, s.mouth_v_m), p(w, s.mouth_v_m)),
        ),
    ]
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
        55..=59 => 59 - (i - 55), // 55<->59, 56<->58, 57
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
