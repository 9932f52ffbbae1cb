//! Expression-dependent skin detail of the synthetic humans: the folds, furrows and bulges that
//! real expressions carry and that the head model's smooth action-unit fields do not.
//!
//! The head model moves the face's landmarks and its broad shape (`embedded`): an AU field is a
//! few centimetres wide and moves skin mostly in the face's plane. Skin that is pushed together
//! by a muscle does more: it folds across the push and bulges beside the fold. A smile deepens
//! the nasolabial fold and pushes the cheek forward; raised brows throw the forehead into
//! transverse lines; the corrugator draws vertical furrows between the brows; the nose wrinkler
//! creases the nasal bridge; the cheek raiser makes crow's feet and a lower-lid bulge. Face
//! models learned from scans carry these as an expression-conditioned displacement map on top of
//! the coarse model (DECA's detail layer); this is the hand-built counterpart, a displacement
//! along the skin's normal per unit of each AU.
//!
//! What it is for: rendering the synthetic humans of `faces generate` (their images), so that an
//! expression shows in the picture as it does on a person. What it is not: part of the head
//! model's geometry. Landmarks, the fit and every `e` stay those of [`crate::HeadModel`]: the
//! detail is applied to the rendered mesh only, along the skin's normal, and it is zero on the
//! vertices of every landmark's triangle (fading in over 1.5 mm, less than the render mesh's
//! spacing), so each landmark sits on the skin exactly where the head model puts it. The price:
//! a fold or bulge stops just short of a landmark (the nasolabial fold at the nostril and the
//! mouth corner, crow's feet at the outer eye corner).
//!
//! Sizes are those of visible folds on adult faces: a deepened nasolabial fold 2-3 mm, forehead
//! lines and glabellar furrows about 1 mm, crow's feet under 1 mm; each a groove a few mm wide,
//! which the render mesh's spacing (about 2.5 mm) resolves.

use facetwin_mjcf::Description;
use facetwin_mjcf::face::build_meshes;
use nalgebra::Vector3;

use crate::embedded::ACTION_UNITS;
use crate::head::{HeadModel, LandmarkEmbedding};

/// The detail is zero within this distance (m, on the face's parameter plane) of a vertex of a
/// landmark's triangle, and full beyond [`HELD_FADE_M`] more.
const HELD_M: f64 = 0.001;
const HELD_FADE_M: f64 = 0.0015;

/// Normal displacement fields, one per action unit, on the render mesh's vertices.
#[derive(Clone, Debug)]
pub struct ExpressionDetail {
    /// `[au][vertex]`: displacement along the outward normal per unit of the AU (m); negative
    /// is a groove.
    depth_m: Vec<Vec<f64>>,
    faces: Vec<[u32; 3]>,
}

/// Gaussian of `d` with width `s`.
fn bump(d: f64, s: f64) -> f64 {
    (-(d * d) / (2.0 * s * s)).exp()
}

/// Distance of `p` from the segment `a`-`b`, and where along it (0 at `a`, 1 at `b`) its foot is.
fn to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let foot = [a[0] + t * ab[0], a[1] + t * ab[1]];
    (
        ((p[0] - foot[0]).powi(2) + (p[1] - foot[1]).powi(2)).sqrt(),
        t,
    )
}

/// A groove of width `s` along `a`-`b`, fading in and out over its ends.
fn groove(p: [f64; 2], a: [f64; 2], b: [f64; 2], s: f64) -> f64 {
    let (d, t) = to_segment(p, a, b);
    bump(d, s) * (std::f64::consts::PI * t).sin().max(0.0).sqrt()
}

impl ExpressionDetail {
    /// The detail of the embedded face, for its head model `head` (`crate::embedded()`, built
    /// once by the caller: the same render mesh, whose landmarks' skin the detail leaves alone).
    pub fn embedded(head: &HeadModel) -> Self {
        Self::from_description(&Description::embedded(), head)
    }

    /// The detail on the render mesh of a description's face, for the head model built from it
    /// (`crate::embedded::from_description`).
    pub fn from_description(desc: &Description, head: &HeadModel) -> Self {
        let shape = &desc.face;
        let mesh = build_meshes(shape).render;
        let (mw, mouth_v) = (shape.mouth_half_width_m, shape.mouth_v_m);
        let [ecu, ecv] = shape.eye_centre_m;
        let [eye_hw, eye_hh] = shape.eye_half_axes_m;
        let eye_bottom = ecv - eye_hh;
        let brow_z = ecv + eye_hh + 0.012;
        let nose_v = shape.nose_tip_v_m;
        let field = |au: &str, uv: [f64; 2]| -> f64 {
            // Both sides alike: the face's half with u ≥ 0.
            let p = [uv[0].abs(), uv[1]];
            match au {
                // Frontalis: transverse forehead lines above the raised brow, medial for AU1,
                // lateral for AU2 (both make them across the forehead).
                "AU1" | "AU2" => {
                    let (cu, su) = if au == "AU1" {
                        (0.0, 0.022)
                    } else {
                        (0.036, 0.018)
                    };
                    let lines: f64 = (0..3)
                        .map(|j| bump(p[1] - (brow_z + 0.013 + 0.009 * f64::from(j)), 0.0022))
                        .sum();
                    -0.0008 * lines * bump(p[0] - cu, su)
                }
                // Corrugator and procerus: vertical furrows between the brows, the brows'
                // medial ends bunched forward, a crease across the root of the nose.
                "AU4" => {
                    let furrow = groove(
                        p,
                        [0.0065, brow_z - 0.012],
                        [0.0075, brow_z + 0.008],
                        0.0018,
                    );
                    let bunch = bump(p[0] - 0.017, 0.006) * bump(p[1] - (brow_z - 0.003), 0.006);
                    let root = bump(p[0], 0.008) * bump(p[1] - (ecv + 0.002), 0.002);
                    -0.0015 * furrow + 0.0015 * bunch - 0.0008 * root
                }
                // Orbicularis oculi, orbital part: the cheek pushed up and forward, a bulge
                // under the lower lid, crow's feet fanning out from the outer eye corner.
                "AU6" => {
                    let cheek =
                        bump(p[0] - 0.034, 0.011) * bump(p[1] - (eye_bottom - 0.014), 0.011);
                    let bag = bump(p[0] - ecu, 0.010) * bump(p[1] - (eye_bottom - 0.004), 0.003);
                    let corner = [ecu + eye_hw + 0.004, ecv];
                    let feet: f64 = [-0.45f64, 0.0, 0.45]
                        .iter()
                        .map(|a| {
                            let end = [corner[0] + 0.012 * a.cos(), corner[1] + 0.012 * a.sin()];
                            groove(p, corner, end, 0.0014)
                        })
                        .sum();
                    0.003 * cheek + 0.001 * bag - 0.0006 * feet
                }
                // Lid tightener: the lower lid bunched.
                "AU7" => {
                    0.0008 * bump(p[0] - ecu, 0.010) * bump(p[1] - (eye_bottom - 0.003), 0.003)
                }
                // Nose wrinkler: transverse creases on the nasal bridge, and the top of the
                // nasolabial fold.
                "AU9" => {
                    let bridge: f64 = [0.004, 0.010]
                        .iter()
                        .map(|dz| bump(p[1] - (ecv - dz), 0.0018))
                        .sum::<f64>()
                        * bump(p[0], 0.010);
                    let fold = groove(p, [0.016, nose_v + 0.004], [0.022, nose_v - 0.010], 0.0022);
                    -0.001 * bridge - 0.0015 * fold
                }
                // Upper lip raiser: the upper nasolabial fold deepens.
                "AU10" => -0.0015 * groove(p, [0.017, nose_v], [0.024, mouth_v + 0.006], 0.0022),
                // Zygomaticus major: the nasolabial fold from the nose wing to below the mouth
                // corner deepens, the cheek lateral to it bulges, a dimple by the corner.
                "AU12" => {
                    let a = [0.019, nose_v - 0.001];
                    let b = [mw + 0.009, mouth_v - 0.009];
                    let fold = groove(p, a, b, 0.0025);
                    let (d, t) = to_segment(p, [a[0] + 0.009, a[1]], [b[0] + 0.009, b[1]]);
                    let cheek = bump(d, 0.008) * (0.3 + 0.7 * (1.0 - t));
                    let dimple = bump(p[0] - (mw + 0.004), 0.002) * bump(p[1] - mouth_v, 0.003);
                    -0.0025 * fold + 0.0025 * cheek - 0.001 * dimple
                }
                // Depressor anguli oris: a short line down from the mouth corner.
                "AU15" => {
                    -0.001
                        * groove(
                            p,
                            [mw + 0.002, mouth_v - 0.003],
                            [mw + 0.006, mouth_v - 0.018],
                            0.002,
                        )
                }
                // Mentalis: the chin boss pushed up and forward, the crease below the lower lip
                // deepened.
                "AU17" => {
                    let sulcus = bump(p[0], 0.015) * bump(p[1] - (mouth_v - 0.013), 0.002);
                    let boss = bump(p[0], 0.010) * bump(p[1] - (mouth_v - 0.024), 0.006);
                    -0.0015 * sulcus + 0.0015 * boss
                }
                // Risorius: a short vertical crease lateral to the stretched corner.
                "AU20" => {
                    -0.0008
                        * groove(
                            p,
                            [mw + 0.008, mouth_v + 0.006],
                            [mw + 0.008, mouth_v - 0.008],
                            0.002,
                        )
                }
                _ => 0.0,
            }
        };
        // The skin under the landmarks is held: the vertices of every landmark's triangle.
        let held: Vec<[f64; 2]> = head
            .landmarks
            .iter()
            .filter_map(|l| match l {
                LandmarkEmbedding::Mesh { face, .. } => head.faces.get(*face),
                _ => None,
            })
            .flatten()
            .filter_map(|&i| mesh.uv.get(i as usize).copied())
            .collect();
        let mask: Vec<f64> = mesh
            .uv
            .iter()
            .map(|uv| {
                let d = held
                    .iter()
                    .map(|h| (uv[0] - h[0]).hypot(uv[1] - h[1]))
                    .fold(f64::INFINITY, f64::min);
                let t = ((d - HELD_M) / HELD_FADE_M).clamp(0.0, 1.0);
                t * t * (3.0 - 2.0 * t)
            })
            .collect();
        let depth_m = ACTION_UNITS
            .iter()
            .map(|(au, _)| {
                mesh.uv
                    .iter()
                    .zip(&mask)
                    .map(|(&uv, m)| m * field(au, uv))
                    .collect()
            })
            .collect();
        Self {
            depth_m,
            faces: head.faces.clone(),
        }
    }

    /// Number of vertices the detail is defined on.
    pub fn vertex_count(&self) -> usize {
        self.depth_m.first().map_or(0, Vec::len)
    }

    /// The mesh `vertices_m` (the head model's, posed) with the detail of `expression` (AU
    /// intensities in [`ACTION_UNITS`] order; negative intensities add nothing: a fold does not
    /// invert) displaced along each vertex's normal. Vertices beyond the detail's mesh, or a
    /// mesh of another size, are returned unchanged.
    pub fn apply(&self, vertices_m: &[[f64; 3]], expression: &[f64]) -> Vec<[f64; 3]> {
        let mut out = vertices_m.to_vec();
        if vertices_m.len() != self.vertex_count() {
            return out;
        }
        let normals = vertex_normals(vertices_m, &self.faces);
        for (k, field) in self.depth_m.iter().enumerate() {
            let e = expression.get(k).copied().unwrap_or(0.0).max(0.0);
            if e == 0.0 {
                continue;
            }
            for ((o, n), d) in out.iter_mut().zip(&normals).zip(field) {
                for c in 0..3 {
                    o[c] += e * d * n[c];
                }
            }
        }
        out
    }
}

/// Area-weighted unit vertex normals of a triangle mesh (zero for a vertex on no triangle).
fn vertex_normals(v: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut n = vec![Vector3::<f64>::zeros(); v.len()];
    for f in faces {
        let idx = f.map(|x| x as usize);
        let Some(p) = idx
            .iter()
            .map(|&i| v.get(i).copied().map(Vector3::from))
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let area_normal = (p[1] - p[0]).cross(&(p[2] - p[0]));
        for i in idx {
            n[i] += area_normal;
        }
    }
    n.iter()
        .map(|x| x.try_normalize(0.0).unwrap_or_else(Vector3::zeros).into())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::embedded::{au_index, embedded};
    use crate::head::LandmarkEmbedding;

    fn with(au: &str, v: f64) -> Vec<f64> {
        let mut e = vec![0.0; ACTION_UNITS.len()];
        e[au_index(au).unwrap()] = v;
        e
    }

    /// Largest displacement (m) of the detail, and its inward (-x) and outward (+x) extremes.
    fn moved(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64, f64) {
        let mut worst: f64 = 0.0;
        let (mut inward, mut outward): (f64, f64) = (0.0, 0.0);
        for (p, q) in a.iter().zip(b) {
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            worst = worst.max((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
            inward = inward.max(-d[0]);
            outward = outward.max(d[0]);
        }
        (worst, inward, outward)
    }

    #[test]
    fn a_neutral_face_is_left_as_the_head_model_made_it() {
        let model = embedded();
        let detail = ExpressionDetail::embedded(&model);
        let v = model.vertices(&model.zero_params()).unwrap();
        assert_eq!(detail.vertex_count(), v.len());
        assert_eq!(detail.apply(&v, &vec![0.0; ACTION_UNITS.len()]), v);
        assert_eq!(
            detail.apply(&v, &with("AU12", -1.0)),
            v,
            "no inverted folds"
        );
        assert_eq!(detail.apply(&v[1..], &with("AU12", 1.0)), v[1..].to_vec());
    }

    #[test]
    fn a_smile_deepens_the_nasolabial_fold_and_pushes_the_cheek_forward() {
        let model = embedded();
        let detail = ExpressionDetail::embedded(&model);
        let mut p = model.zero_params();
        p.expression = with("AU12", 1.0);
        let v = model.vertices(&p).unwrap();
        let (worst, inward, outward) = moved(&v, &detail.apply(&v, &p.expression));
        assert!(inward > 0.001, "fold {:.2} mm deep", inward * 1e3);
        assert!(outward > 0.0015, "cheek {:.2} mm forward", outward * 1e3);
        assert!(
            worst < 0.004,
            "nothing moves more than a fold: {:.2} mm",
            worst * 1e3
        );
        // Raised brows line the forehead, the corrugator furrows the glabella.
        for au in ["AU1", "AU2", "AU4", "AU6", "AU9", "AU17"] {
            p.expression = with(au, 1.0);
            let v = model.vertices(&p).unwrap();
            let (_, inward, _) = moved(&v, &detail.apply(&v, &p.expression));
            assert!(inward > 0.0004, "{au}: {:.2} mm", inward * 1e3);
        }
    }

    #[test]
    fn the_landmarks_skin_stays_where_the_head_model_puts_it() {
        // The landmarks are the head model's: the detail leaves the skin they sit on where it
        // is, even with every AU at full intensity.
        let model = embedded();
        let detail = ExpressionDetail::embedded(&model);
        let mut p = model.zero_params();
        p.expression = vec![1.0; ACTION_UNITS.len()];
        let v = model.vertices(&p).unwrap();
        let d = detail.apply(&v, &p.expression);
        let mut worst: f64 = 0.0;
        for l in &model.landmarks {
            if let LandmarkEmbedding::Mesh { face, .. } = l {
                for &i in &model.faces[*face] {
                    let (a, b) = (v[i as usize], d[i as usize]);
                    worst = worst.max(
                        ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2))
                            .sqrt(),
                    );
                }
            }
        }
        assert_eq!(worst, 0.0, "{:.3} mm", worst * 1e3);
    }
}
