//! Emission of the description as MJCF XML plus assets (skin texture, landmark file).
//!
//! The output is a pure function of the [`Description`]: numbers are printed with a fixed
//! precision, nothing depends on hash-map order or the clock, so the checked-in files under
//! `mjcf/generated/` can be compared byte for byte with a fresh build.
//!
//! Model layout (body tree): `torso` → `neck` (yaw, pitch, roll) → `head` (nod) → `skull`
//! (the head-centre frame, equal to the world frame at the neutral pose). The skull carries the
//! skin flex, the eyes and lids, the linkage bodies of the upper face and the `jaw` (hinge), which
//! carries the linkages of the lower lip and chin. Every facial linkage is a slide joint driven by a
//! position actuator (a held stepper) whose pad body carries a patch of the skin's vertices (see
//! [`crate::holds`]).
//! Which vertices are pinned, keyed and gripped is decided by the [`Rig`]; this module only writes it.

use std::fmt::Write as _;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::actuators::{ACTUATORS, Motion};
use crate::description::{Description, Mount};
use crate::error::MjcfError;
use crate::holds::{Holder, Holds, pad_axes};
use crate::landmarks::{LandmarkSet, landmark_set};
use crate::rig::Rig;
use crate::vec3::{normalise, sub, triangle_area};

/// Base name of the generated files.
pub const MODEL_NAME: &str = "pengrui";
/// Name of the MuJoCo skin that renders the face.
pub const SKIN_NAME: &str = "face_skin";
/// Name of the flex that simulates the face.
pub const FLEX_NAME: &str = "skin";
/// Name of the robot camera.
pub const CAMERA_NAME: &str = "face_cam";
/// The body that carries the face (fixed in the world; the neck moves the room around it).
pub const SKULL_BODY: &str = "skull";
/// The body (on the skull, at its frame) that holds the skin flex and gives its vertex joints the
/// soft-tissue defaults.
pub const TISSUE_BODY: &str = "tissue";
/// One generated file.
#[derive(Clone, Debug)]
pub struct GeneratedFile {
    pub name: String,
    pub bytes: Vec<u8>,
}

/// The generated model: MJCF text, its assets, and facts about it.
#[derive(Clone, Debug)]
pub struct GeneratedModel {
    pub files: Vec<GeneratedFile>,
    pub landmarks: LandmarkSet,
    pub physics_vertices: usize,
    pub render_vertices: usize,
    /// SHA-256 of all generated files, hex.
    pub model_hash: String,
}

impl GeneratedModel {
    /// Writes every file into `dir` (created if missing).
    pub fn write_to(&self, dir: &Path) -> Result<(), MjcfError> {
        std::fs::create_dir_all(dir).map_err(|source| MjcfError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        for f in &self.files {
            let path = dir.join(&f.name);
            std::fs::write(&path, &f.bytes).map_err(|source| MjcfError::Io { path, source })?;
        }
        Ok(())
    }

    /// The MJCF XML text.
    pub fn xml(&self) -> &str {
        self.files
            .iter()
            .find(|f| f.name.ends_with(".xml"))
            .and_then(|f| std::str::from_utf8(&f.bytes).ok())
            .unwrap_or("")
    }
}

/// Formats a number with fixed precision, without trailing zeros or negative zero.
fn num(x: f64) -> String {
    let mut s = format!("{x:.6}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

/// Triangles as MJCF index text (`element=`, `face=`).
fn tris_text(tris: &[[usize; 3]]) -> String {
    let t: Vec<String> = tris
        .iter()
        .map(|t| format!("{} {} {}", t[0], t[1], t[2]))
        .collect();
    t.join(" ")
}

fn v3(p: [f64; 3]) -> String {
    format!("{} {} {}", num(p[0]), num(p[1]), num(p[2]))
}

/// A closed thin shell over a band of a sphere (for eyelids): azimuth ±`az` about z, elevation
/// `el0..el1`, radii `r0 < r1`. Returns (vertices, faces).
fn lid_mesh(az: f64, el0: f64, el1: f64, r0: f64, r1: f64) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let (na, ne) = (14usize, 8usize);
    let mut verts = Vec::new();
    for layer in 0..2 {
        let r = if layer == 0 { r1 } else { r0 };
        for j in 0..=ne {
            let el = el0 + (el1 - el0) * j as f64 / ne as f64;
            for i in 0..=na {
                let a = -az + 2.0 * az * i as f64 / na as f64;
                verts.push([r * el.cos() * a.cos(), r * el.cos() * a.sin(), r * el.sin()]);
            }
        }
    }
    let id = |layer: usize, i: usize, j: usize| layer * (na + 1) * (ne + 1) + j * (na + 1) + i;
    let mut faces = Vec::new();
    for j in 0..ne {
        for i in 0..na {
            let (a, b, c, d) = (
                id(0, i, j),
                id(0, i + 1, j),
                id(0, i + 1, j + 1),
                id(0, i, j + 1),
            );
            faces.push([a, b, c]);
            faces.push([a, c, d]);
            let (a, b, c, d) = (
                id(1, i, j),
                id(1, i + 1, j),
                id(1, i + 1, j + 1),
                id(1, i, j + 1),
            );
            faces.push([a, c, b]);
            faces.push([a, d, c]);
        }
    }
    // Stitch the four rims.
    for i in 0..na {
        for &j in &[0, ne] {
            let (a, b, c, d) = (id(0, i, j), id(0, i + 1, j), id(1, i + 1, j), id(1, i, j));
            if j == 0 {
                faces.push([a, c, b]);
                faces.push([a, d, c]);
            } else {
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            }
        }
    }
    for j in 0..ne {
        for &i in &[0, na] {
            let (a, b, c, d) = (id(0, i, j), id(0, i, j + 1), id(1, i, j + 1), id(1, i, j));
            if i == 0 {
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            } else {
                faces.push([a, c, b]);
                faces.push([a, d, c]);
            }
        }
    }
    (verts, faces)
}

/// Centre and half axes of the cranium (the hair), head frame.
/// It lies behind the mask everywhere (its top edge included, within 1.5 mm, so no seam shows)
/// and well behind the eyeballs: the hair on the mask itself is in the skin texture.
const CRANIUM_POS_M: [f64; 3] = [-0.025, 0.0, 0.06];
const CRANIUM_SIZE_M: [f64; 3] = [0.08, 0.077, 0.075];
/// Height of the hairline at the midline (trichion).
const HAIRLINE_V_M: f64 = 0.087;
/// Height of the middle of the ears (from the brow to the nose base).
const EAR_V_M: f64 = 0.004;
/// Where the sides of the head end behind the mask (x), and how much they widen toward it.
const HEAD_SIDES_BACK_M: f64 = -0.035;
const HEAD_SIDES_FLARE: f64 = 1.04;

fn smoothstep01(x: f64) -> f64 {
    let t = x.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Heights (z, above the eye centre) of the highest point of the fissure's upper margin and the
/// lowest of its lower margin: where the lids rest at the neutral command.
fn lid_rest_heights(s: &crate::description::FaceShape) -> (f64, f64) {
    let ecv = s.eye_centre_m[1];
    let ts = (0..=200).map(|i| -1.0 + 2.0 * f64::from(i) / 200.0);
    let upper = ts
        .clone()
        .map(|t| s.lid_margin(t, true, 1.0)[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let lower = ts
        .map(|t| s.lid_margin(t, false, 1.0)[1])
        .fold(f64::INFINITY, f64::min);
    (upper - ecv, lower - ecv)
}

/// The sides of the head: a band from the mask's outline (at the skin's depth, so it meets the
/// pinned border exactly) straight back to behind the ears, double-sided.
fn head_sides_mesh(s: &crate::description::FaceShape) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let n = 160usize;
    let c = [0.0, 0.5 * (s.top_m + s.chin_m)];
    let ring: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let ang = std::f64::consts::TAU * i as f64 / n as f64;
            let dir = [ang.cos(), ang.sin()];
            let (mut lo, mut hi) = (0.0, 0.3);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if s.outline_level(c[0] + dir[0] * mid, c[1] + dir[1] * mid) < 1.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            [c[0] + dir[0] * lo, c[1] + dir[1] * lo]
        })
        .collect();
    let mut verts = Vec::new();
    for _layer in 0..2 {
        for p in &ring {
            verts.push([s.depth(p[0], p[1]), p[0], p[1]]);
        }
        for p in &ring {
            verts.push([HEAD_SIDES_BACK_M, p[0] * HEAD_SIDES_FLARE, p[1]]);
        }
    }
    let mut faces = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        for layer in 0..2 {
            let o = layer * 2 * n;
            let (f0, f1, b0, b1) = (o + i, o + j, o + n + i, o + n + j);
            if layer == 0 {
                faces.push([f0, b0, b1]);
                faces.push([f0, b1, f1]);
            } else {
                faces.push([f0, b1, b0]);
                faces.push([f0, f1, b1]);
            }
        }
    }
    (verts, faces)
}

/// The skin albedo texture: skin tone with lips, brows and a little colour on the cheeks.
fn skin_texture(desc: &Description) -> Result<Vec<u8>, MjcfError> {
    let s = &desc.face;
    let size = 256usize;
    let mut rgb = vec![0u8; size * size * 3];
    let [_, ecv] = s.eye_centre_m;
    for row in 0..size {
        for col in 0..size {
            // Texture (col, row) -> parameter point; row 0 is the top of the face.
            let u = -s.half_width_m + 2.0 * s.half_width_m * (col as f64 + 0.5) / size as f64;
            let v = s.top_m - (s.top_m - s.chin_m) * (row as f64 + 0.5) / size as f64;
            let mut c = [0.87, 0.70, 0.60];
            let mix = |c: &mut [f64; 3], to: [f64; 3], t: f64| {
                for k in 0..3 {
                    c[k] += (to[k] - c[k]) * t.clamp(0.0, 1.0);
                }
            };
            // Cheek colour.
            let cheek = (-((u.abs() - 0.042) / 0.016).powi(2)
                - ((v - (ecv - 0.037)) / 0.014).powi(2))
            .exp();
            mix(&mut c, [0.88, 0.58, 0.52], 0.5 * cheek);
            // Lips: the vermilion, between its borders (the same curves the lip landmarks lie
            // on), softened over half a millimetre.
            let w = s.mouth_half_width_m;
            if u.abs() < w {
                let above = (s.vermilion_upper_v(u) - v) / 0.0005;
                let below = (v - s.vermilion_lower_v(u)) / 0.0005;
                let lip = above.min(below).clamp(0.0, 1.0);
                let corner = ((w - u.abs()) / 0.0015).clamp(0.0, 1.0);
                mix(&mut c, [0.72, 0.40, 0.40], lip * corner);
            }
            // Brows: a band along the brow centre line (where the brow landmarks lie), tapering
            // outward and fading in at the inner head.
            if let Some(centre) = s.brow_centre_v(u.abs()) {
                let (inner, outer) = s.brow_span();
                let t = (u.abs() - inner) / (outer - inner);
                let half = 0.0032 * (1.0 - 0.5 * t);
                let d = ((v - centre) / half).abs();
                let edge = (t / 0.12).min((1.0 - t) / 0.1).clamp(0.0, 1.0);
                mix(
                    &mut c,
                    [0.27, 0.19, 0.14],
                    (1.0 - d).clamp(0.0, 0.5) * 2.0 * edge,
                );
            }
            // Hair: above the hairline (a slight temporal recession either side of the
            // midline) and down the temples to the top of the ears, where the cranium's hair
            // takes over behind the mask's edge.
            let recess = 0.004 * (-((u.abs() - 0.03) / 0.012).powi(2)).exp();
            let hairline = HAIRLINE_V_M + recess;
            let temple = 0.011 * smoothstep01((v - (EAR_V_M + 0.03)) / 0.04);
            let inset = s.outline_half_width(v) - u.abs();
            let hair = ((v - hairline) / 0.0015)
                .max((temple - inset) / 0.0015)
                .clamp(0.0, 1.0);
            mix(&mut c, [0.17, 0.12, 0.09], hair);
            let i = (row * size + col) * 3;
            for k in 0..3 {
                rgb[i + k] = (c[k] * 255.0).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, size as u32, size as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| MjcfError::Invalid {
            field: "texture".into(),
            message: e.to_string(),
        };
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(&rgb).map_err(err)?;
    }
    Ok(out)
}

/// Generates the MJCF model and its assets from a description.
pub fn generate(desc: &Description) -> Result<GeneratedModel, MjcfError> {
    let rig = Rig::build(desc)?;
    let Rig {
        anchors,
        meshes,
        anchor_vertex,
        k_vertex,
        ..
    } = &rig;
    let phys = &meshes.physics;
    let nphys = phys.uv.len();
    let s = &desc.face;
    let mech = &desc.mechanics;
    let hinge = [mech.jaw_hinge_m[0], 0.0, mech.jaw_hinge_m[1]];
    let holds = Holds::of(&rig, hinge);

    let mut x = String::new();
    let w = &mut x;
    let sim = &desc.sim;
    let sil = &desc.silicone;
    let damp_time = 0.002;
    let _ = writeln!(
        w,
        "<!-- Generated by `facetwin model build` from the description {}; do not edit. -->",
        desc.robot_id
    );
    let _ = writeln!(w, "<mujoco model=\"{MODEL_NAME}\">");
    let _ = writeln!(
        w,
        "  <compiler angle=\"radian\" inertiafromgeom=\"false\" autolimits=\"true\"/>"
    );
    let _ = writeln!(
        w,
        "  <option integrator=\"discrete\" solver=\"CG\" tolerance=\"1e-3\" timestep=\"{}\" gravity=\"0 0 -9.81\">\n    <flag contact=\"disable\"/>\n  </option>",
        num(sim.timestep_secs)
    );
    let _ = writeln!(
        w,
        "  <visual>\n    <global offwidth=\"1024\" offheight=\"1024\"/>\n    <quality shadowsize=\"2048\"/>\n    <headlight ambient=\"0.32 0.32 0.32\" diffuse=\"0.45 0.45 0.45\" specular=\"0.05 0.05 0.05\"/>\n  </visual>"
    );
    // Assets.
    let tex_name = format!("{MODEL_NAME}_skin.png");
    // Defaults of the free skin vertices' joints (their bodies sit in the `tissue` body).
    let _ = writeln!(
        w,
        "  <default>\n    <default class=\"tissue\">\n      <joint stiffness=\"{}\" armature=\"{}\"/>\n    </default>\n  </default>",
        num(*k_vertex),
        num(sim.skin_armature_kg)
    );
    let _ = writeln!(w, "  <asset>");
    let _ = writeln!(
        w,
        "    <texture name=\"skin\" type=\"2d\" file=\"{tex_name}\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"skin\" texture=\"skin\" specular=\"0.12\" shininess=\"0.25\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"head\" rgba=\"0.86 0.69 0.59 1\" specular=\"0.1\" shininess=\"0.2\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"sclera\" rgba=\"0.96 0.95 0.93 1\" specular=\"0.5\" shininess=\"0.8\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"iris\" rgba=\"0.33 0.22 0.13 1\" specular=\"0.4\" shininess=\"0.8\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"pupil\" rgba=\"0.03 0.03 0.03 1\" specular=\"0.6\" shininess=\"0.9\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"cavity\" rgba=\"0.25 0.07 0.07 1\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"socket\" rgba=\"0.42 0.24 0.23 1\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"hair\" rgba=\"0.17 0.12 0.09 1\" specular=\"0.05\" shininess=\"0.1\"/>"
    );
    let _ = writeln!(
        w,
        "    <material name=\"teeth\" rgba=\"0.93 0.91 0.85 1\"/>"
    );
    let _ = writeln!(w, "    <material name=\"cloth\" rgba=\"0.18 0.2 0.24 1\"/>");
    let _ = writeln!(
        w,
        "    <material name=\"backdrop\" rgba=\"0.55 0.58 0.62 1\"/>"
    );
    let r_eye = mech.eyeball_radius_m;
    // The lids rest on the fissure's margins: at the neutral command (0 rad, the most open) the
    // upper lid's edge is level with the highest point of the skin's upper margin and the lower
    // lid's with the lowest of the lower margin, so the skin margin is what the camera sees (and
    // where the eye landmarks lie) and the lids show only as they close.
    let (lid_r0, lid_r1) = (r_eye + 0.0003, r_eye + 0.0011);
    let (upper_z_m, lower_z_m) = lid_rest_heights(s);
    let el_upper = (upper_z_m / lid_r1).clamp(-1.0, 1.0).asin();
    let el_lower = (lower_z_m / lid_r1).clamp(-1.0, 1.0).asin();
    for (name, el0, el1) in [
        ("lid_upper", el_upper, 1.75f64),
        ("lid_lower", -1.75, el_lower),
    ] {
        let (verts, faces) = lid_mesh(1.45, el0, el1, lid_r0, lid_r1);
        let vs: Vec<String> = verts.iter().map(|&p| v3(p)).collect();
        let fs: Vec<String> = faces
            .iter()
            .map(|f| format!("{} {} {}", f[0], f[1], f[2]))
            .collect();
        let _ = writeln!(
            w,
            "    <mesh name=\"{name}\" vertex=\"{}\" face=\"{}\"/>",
            vs.join(" "),
            fs.join(" ")
        );
    }
    {
        let (verts, faces) = head_sides_mesh(s);
        let vs: Vec<String> = verts.iter().map(|&p| v3(p)).collect();
        let fs: Vec<String> = faces
            .iter()
            .map(|f| format!("{} {} {}", f[0], f[1], f[2]))
            .collect();
        let _ = writeln!(
            w,
            "    <mesh name=\"head_sides\" inertia=\"shell\" vertex=\"{}\" face=\"{}\"/>",
            vs.join(" "),
            fs.join(" ")
        );
    }
    let _ = writeln!(w, "  </asset>");

    // World.
    let cam = &desc.camera;
    let fwd = normalise(sub(cam.target_m, cam.pos_m));
    // Image right = forward x world-up; image up = right x forward.
    let up_w = [0.0, 0.0, 1.0];
    let right = normalise([
        fwd[1] * up_w[2] - fwd[2] * up_w[1],
        fwd[2] * up_w[0] - fwd[0] * up_w[2],
        fwd[0] * up_w[1] - fwd[1] * up_w[0],
    ]);
    let up = [
        right[1] * fwd[2] - right[2] * fwd[1],
        right[2] * fwd[0] - right[0] * fwd[2],
        right[0] * fwd[1] - right[1] * fwd[0],
    ];
    let _ = writeln!(w, "  <worldbody>");
    // The neck is modelled inverted: the skull is fixed in the world and the neck chain carries
    // the torso and the room (camera, lights, backdrop) around it. Relative motion is the same, so
    // the camera sees a turning head; but the skin's DOFs stay in a kinematic tree of their own.
    // (Under the neck, every skin vertex couples with the neck joints in the mass matrix and the
    // discrete integrator's effective-metric solve stops converging; see mjcf/README.md.)
    let _ = writeln!(w, "    <body name=\"skull\" pos=\"0 0 0\">");
    let nb = mech.neck_base_m;
    let nkp = sim.neck_kp;
    let neck_damping = |kp: f64| num(kp * damp_time);
    let skull_base = [0.0, 0.0, -0.09];
    // The head around the mask: the cranium (short hair: it comes through the top of the mask
    // at the hairline), the sides of the face from the mask's outline back to the neck (so the
    // jaw line is the silhouette), and the ears.
    let _ = writeln!(
        w,
        "      <geom name=\"cranium\" type=\"ellipsoid\" pos=\"{}\" size=\"{}\" material=\"hair\"/>",
        v3(CRANIUM_POS_M),
        v3(CRANIUM_SIZE_M)
    );
    let _ = writeln!(
        w,
        "      <geom name=\"head_sides\" type=\"mesh\" mesh=\"head_sides\" material=\"head\" contype=\"0\" conaffinity=\"0\"/>"
    );
    for (side, sign) in [("l", 1.0), ("r", -1.0)] {
        let _ = writeln!(
            w,
            "      <geom name=\"ear_{side}\" type=\"ellipsoid\" pos=\"{}\" euler=\"0 0 {}\" size=\"0.016 0.0045 0.031\" material=\"head\"/>",
            v3([
                -0.012,
                sign * (s.outline_half_width(EAR_V_M) + 0.006),
                EAR_V_M
            ]),
            num(-sign * 0.35)
        );
    }
    let _ = writeln!(
        w,
        "      <body name=\"neck\" pos=\"{}\" gravcomp=\"1\">",
        v3(skull_base)
    );
    let _ = writeln!(
        w,
        "        <inertial pos=\"0 0 0\" mass=\"0.01\" diaginertia=\"1e-6 1e-6 1e-6\"/>"
    );
    let _ = writeln!(
        w,
        "        <joint name=\"head_nod\" type=\"hinge\" axis=\"0 -1 0\" damping=\"{}\"/>",
        neck_damping(nkp)
    );
    let _ = writeln!(
        w,
        "        <geom name=\"neck\" type=\"capsule\" fromto=\"0 0 0 {}\" size=\"0.042\" material=\"head\"/>",
        v3(sub(nb, skull_base))
    );
    let _ = writeln!(
        w,
        "        <body name=\"torso\" pos=\"{}\" gravcomp=\"1\">",
        v3(sub(nb, skull_base))
    );
    let _ = writeln!(
        w,
        "          <inertial pos=\"0 0 0\" mass=\"0.01\" diaginertia=\"1e-6 1e-6 1e-6\"/>"
    );
    let _ = writeln!(
        w,
        "          <joint name=\"neck_roll\" type=\"hinge\" axis=\"-1 0 0\" damping=\"{}\"/>",
        neck_damping(nkp)
    );
    let _ = writeln!(
        w,
        "          <joint name=\"neck_pitch\" type=\"hinge\" axis=\"0 1 0\" damping=\"{}\"/>",
        neck_damping(nkp)
    );
    let _ = writeln!(
        w,
        "          <joint name=\"neck_yaw\" type=\"hinge\" axis=\"0 0 -1\" damping=\"{}\"/>",
        neck_damping(nkp)
    );
    let _ = writeln!(
        w,
        "          <geom name=\"shoulders\" type=\"box\" pos=\"-0.01 0 -0.13\" size=\"0.09 0.2 0.06\" material=\"cloth\"/>"
    );
    // The room hangs off the torso; its frame equals the world frame at the neutral pose.
    let _ = writeln!(
        w,
        "          <body name=\"room\" pos=\"{}\" gravcomp=\"1\">",
        v3([-nb[0], -nb[1], -nb[2]])
    );
    let _ = writeln!(
        w,
        "            <inertial pos=\"0 0 0\" mass=\"0.01\" diaginertia=\"1e-6 1e-6 1e-6\"/>"
    );
    let _ = writeln!(
        w,
        "            <light name=\"key\" pos=\"0.6 0.35 0.45\" dir=\"-0.75 -0.4 -0.5\" directional=\"true\" diffuse=\"0.5 0.48 0.45\" specular=\"0.1 0.1 0.1\" castshadow=\"false\"/>"
    );
    let _ = writeln!(
        w,
        "            <light name=\"fill\" pos=\"0.6 -0.4 0.1\" dir=\"-0.8 0.5 -0.1\" directional=\"true\" diffuse=\"0.2 0.2 0.22\" specular=\"0 0 0\" castshadow=\"false\"/>"
    );
    let _ = writeln!(
        w,
        "            <camera name=\"{CAMERA_NAME}\" pos=\"{}\" xyaxes=\"{} {}\" fovy=\"{}\" resolution=\"{} {}\"/>",
        v3(cam.pos_m),
        v3(right),
        v3(up),
        num(cam.fovy_deg),
        cam.width_px,
        cam.height_px
    );
    let _ = writeln!(
        w,
        "            <geom name=\"backdrop\" type=\"box\" pos=\"-0.35 0 0\" size=\"0.005 1 1\" material=\"backdrop\"/>"
    );
    let _ = writeln!(w, "          </body>\n        </body>\n      </body>");
    // Back of the head, sockets, mouth cavity, upper teeth.
    let [ecu, ecv] = s.eye_centre_m;
    let eye_x = s.depth(ecu, ecv) - mech.eyeball_inset_m;
    for (side, sign) in [("l", 1.0), ("r", -1.0)] {
        let _ = writeln!(
            w,
            "            <geom name=\"socket_{side}\" type=\"ellipsoid\" pos=\"{}\" size=\"0.006 0.017 0.01\" material=\"socket\"/>",
            v3([eye_x - 0.003, sign * ecu, ecv])
        );
    }
    let mv = s.mouth_v_m;
    let mouth_x = s.depth(0.0, mv);
    let _ = writeln!(
        w,
        "            <geom name=\"mouth_cavity\" type=\"ellipsoid\" pos=\"{}\" size=\"0.012 {} 0.014\" material=\"cavity\"/>",
        v3([mouth_x - 0.022, 0.0, mv - 0.003]),
        num(s.mouth_half_width_m * 1.05)
    );
    let _ = writeln!(
        w,
        "            <geom name=\"teeth_upper\" type=\"box\" pos=\"{}\" size=\"0.003 {} 0.0035\" material=\"teeth\"/>",
        v3([mouth_x - 0.0085, 0.0, mv + 0.0045]),
        num(s.mouth_half_width_m * 0.62)
    );

    // Eyes and lids.
    for (side, sign) in [("l", 1.0), ("r", -1.0)] {
        let c = [eye_x, sign * ecu, ecv];
        let _ = writeln!(
            w,
            "            <body name=\"eye_{side}\" pos=\"{}\">",
            v3(c)
        );
        let _ = writeln!(
            w,
            "              <inertial pos=\"0 0 0\" mass=\"0.005\" diaginertia=\"3e-7 3e-7 3e-7\"/>"
        );
        let rkp = sim.rotary_kp;
        let _ = writeln!(
            w,
            "              <joint name=\"eye_{side}_yaw\" type=\"hinge\" axis=\"0 0 1\" damping=\"{}\"/>",
            num(rkp * damp_time)
        );
        let _ = writeln!(
            w,
            "              <joint name=\"eye_{side}_pitch\" type=\"hinge\" axis=\"0 -1 0\" damping=\"{}\"/>",
            num(rkp * damp_time)
        );
        let _ = writeln!(
            w,
            "              <geom name=\"sclera_{side}\" type=\"sphere\" size=\"{}\" material=\"sclera\"/>",
            num(r_eye)
        );
        // Iris and pupil: flattened ellipsoids whose rims sit on the eyeball, so no sclera
        // shows through them (a flat disc inside the sphere's front showed a white ring); the
        // iris bulges about as much as a cornea.
        let iris_r = r_eye * 0.48;
        let iris_x = (r_eye * r_eye - iris_r * iris_r).sqrt();
        let iris_bulge = r_eye - iris_x + 0.0003;
        let _ = writeln!(
            w,
            "              <geom name=\"iris_{side}\" type=\"ellipsoid\" pos=\"{}\" size=\"{} {} {}\" material=\"iris\"/>",
            v3([iris_x, 0.0, 0.0]),
            num(iris_bulge),
            num(iris_r),
            num(iris_r)
        );
        let pupil_r = r_eye * 0.18;
        let pupil_x = iris_x + iris_bulge * (1.0 - (pupil_r / iris_r).powi(2)).sqrt();
        let _ = writeln!(
            w,
            "              <geom name=\"pupil_{side}\" type=\"ellipsoid\" pos=\"{}\" size=\"0.0004 {} {}\" material=\"pupil\"/>",
            v3([pupil_x, 0.0, 0.0]),
            num(pupil_r),
            num(pupil_r)
        );
        let _ = writeln!(w, "            </body>");
        for (lid, axis) in [("upper", "0 1 0"), ("lower", "0 -1 0")] {
            let _ = writeln!(
                w,
                "            <body name=\"lid_{lid}_{side}\" pos=\"{}\">",
                v3(c)
            );
            let _ = writeln!(
                w,
                "              <inertial pos=\"0 0 0\" mass=\"0.002\" diaginertia=\"1e-7 1e-7 1e-7\"/>"
            );
            let _ = writeln!(
                w,
                "              <joint name=\"lid_{lid}_{side}\" type=\"hinge\" axis=\"{axis}\" damping=\"{}\"/>",
                num(sim.rotary_kp * damp_time)
            );
            let _ = writeln!(
                w,
                "              <geom name=\"lid_{lid}_{side}\" type=\"mesh\" mesh=\"lid_{lid}\" material=\"head\"/>"
            );
            let _ = writeln!(w, "            </body>");
        }
    }

    // Linkages: a slide joint per facial actuator, on the skull or the jaw.
    let linkage = |w: &mut String, indent: &str, ai: usize, origin: [f64; 3]| {
        let a = &anchors[ai];
        let p = sub(phys.pos[anchor_vertex[ai]], origin);
        let dir = normalise(a.pull);
        let _ = writeln!(
            w,
            "{indent}<body name=\"link_{}\" pos=\"{}\">",
            a.actuator,
            v3(p)
        );
        let _ = writeln!(
            w,
            "{indent}  <inertial pos=\"0 0 0\" mass=\"0.004\" diaginertia=\"1e-7 1e-7 1e-7\"/>"
        );
        let _ = writeln!(
            w,
            "{indent}  <joint name=\"{}\" type=\"slide\" axis=\"{}\" damping=\"{}\"/>",
            a.actuator,
            v3(dir),
            num(sim.linear_kp * damp_time)
        );
        // The compliant coupler between the rod and its pad (see `SimSettings::coupler_n_per_m`):
        // the pad is a body of its own on a spring along the pull axis.
        let pad_indent = if let Some(kc) = sim.coupler_n_per_m {
            let _ = writeln!(
                w,
                "{indent}  <body name=\"pad_{}\" pos=\"0 0 0\">",
                a.actuator
            );
            let _ = writeln!(
                w,
                "{indent}    <inertial pos=\"0 0 0\" mass=\"0.002\" diaginertia=\"1e-7 1e-7 1e-7\"/>"
            );
            let _ = writeln!(
                w,
                "{indent}    <joint name=\"{}_coupler\" type=\"slide\" axis=\"{}\" stiffness=\"{}\" damping=\"{}\"/>",
                a.actuator,
                v3(dir),
                num(kc),
                num(kc * damp_time)
            );
            format!("{indent}  ")
        } else {
            indent.to_string()
        };
        // The pushrod's ball joints leave the pad free to swing across the pull axis; the
        // rod's guide and the silicone around the pad give a small lateral stiffness. Without
        // this the pad was held in all three directions, so a neighbouring linkage could not
        // move the skin its pad sits in (lip_stretch moved the mouth corner by 1.0 mm).
        for (k, axis) in pad_axes(a.pull)[1..].iter().enumerate() {
            let _ = writeln!(
                w,
                "{pad_indent}  <joint name=\"{}_lateral{k}\" type=\"slide\" axis=\"{}\" stiffness=\"{}\" damping=\"{}\"/>",
                a.actuator,
                v3(*axis),
                num(sim.linkage_lateral_n_per_m),
                num(sim.linkage_lateral_n_per_m * damp_time)
            );
        }
        let _ = writeln!(
            w,
            "{pad_indent}  <geom name=\"pad_{}\" type=\"sphere\" size=\"0.002\" rgba=\"0.9 0.2 0.2 1\" group=\"4\"/>",
            a.actuator
        );
        if sim.coupler_n_per_m.is_some() {
            let _ = writeln!(w, "{indent}  </body>");
        }
        let _ = writeln!(w, "{indent}</body>");
    };
    for (ai, a) in anchors.iter().enumerate() {
        if a.mount == Mount::Skull {
            linkage(w, "            ", ai, [0.0; 3]);
        }
    }
    let _ = writeln!(w, "            <body name=\"jaw\" pos=\"{}\">", v3(hinge));
    let _ = writeln!(
        w,
        "              <inertial pos=\"0.06 0 -0.05\" mass=\"0.08\" diaginertia=\"1e-4 1e-4 1e-4\"/>"
    );
    let _ = writeln!(
        w,
        "              <joint name=\"jaw\" type=\"hinge\" axis=\"0 1 0\" stiffness=\"{}\" damping=\"{}\"/>",
        num(holds.jaw_stiffness_nm_per_rad),
        num(sim.jaw_kp * damp_time)
    );
    let _ = writeln!(
        w,
        "              <geom name=\"teeth_lower\" type=\"box\" pos=\"{}\" size=\"0.003 {} 0.003\" material=\"teeth\"/>",
        v3(sub([mouth_x - 0.0095, 0.0, mv - 0.005], hinge)),
        num(s.mouth_half_width_m * 0.55)
    );
    for (ai, a) in anchors.iter().enumerate() {
        if a.mount == Mount::Jaw {
            linkage(w, "              ", ai, hinge);
        }
    }
    let _ = writeln!(w, "            </body>");

    // The skin flex.
    let area: f64 = phys
        .tris
        .iter()
        .map(|t| triangle_area(phys.pos[t[0]], phys.pos[t[1]], phys.pos[t[2]]))
        .sum();
    // The skin's true mass: gravity pulls on what the silicone weighs.
    let mass = area * sil.thickness_m * sil.density_kg_m3;
    // The body that holds each physics vertex and that body's rest position in the world (every
    // body is unrotated at the rest pose; the skull frame is the world frame there).
    let holder_body = |i: usize| -> (String, [f64; 3]) {
        match holds.holder[i] {
            Holder::Free => (format!("{FLEX_NAME}_{i}"), phys.pos[i]),
            Holder::Skull => (TISSUE_BODY.to_string(), [0.0; 3]),
            Holder::Jaw => ("jaw".to_string(), hinge),
            Holder::Pad(ai) => {
                let body = if sim.coupler_n_per_m.is_some() {
                    format!("pad_{}", anchors[ai].actuator)
                } else {
                    format!("link_{}", anchors[ai].actuator)
                };
                (body, phys.pos[anchor_vertex[ai]])
            }
        }
    };
    // The soft tissue under the skin: the `tissue` class gives every translational DOF of every
    // free skin vertex a spring to its rest place (a Winkler foundation, see SoftTissue) and the
    // conditioning armature. Joint stiffness is integrated implicitly by the discrete integrator.
    // A free vertex is a body of its own with three slide joints; every vertex carries an equal
    // share of the skin's mass, as MuJoCo's flexcomp gives it.
    let _ = writeln!(
        w,
        "            <body name=\"{TISSUE_BODY}\" childclass=\"tissue\">"
    );
    let vertex_mass = mass / nphys.max(1) as f64;
    // Rotational inertia only has to be positive (a vertex body does not rotate); in scientific
    // notation, as the fixed-point numbers elsewhere would print it as 0.
    let inertia = format!("{:.6e}", vertex_mass * 1e-4);
    for i in (0..nphys).filter(|&i| holds.holder[i] == Holder::Free) {
        let _ = writeln!(
            w,
            "              <body name=\"{FLEX_NAME}_{i}\" pos=\"{}\">\n                <inertial pos=\"0 0 0\" mass=\"{}\" diaginertia=\"{} {} {}\"/>\n                <joint type=\"slide\" axis=\"1 0 0\"/>\n                <joint type=\"slide\" axis=\"0 1 0\"/>\n                <joint type=\"slide\" axis=\"0 0 1\"/>\n              </body>",
            v3(phys.pos[i]),
            num(vertex_mass),
            inertia,
            inertia,
            inertia
        );
    }
    let _ = writeln!(w, "            </body>");
    let _ = writeln!(w, "    </body>\n  </worldbody>");

    // The skin flex: each vertex a point of its holder's body (see `holds`).
    let bodies: Vec<String> = (0..nphys).map(|i| holder_body(i).0).collect();
    let locals: Vec<String> = (0..nphys)
        .map(|i| v3(sub(phys.pos[i], holder_body(i).1)))
        .collect();
    let _ = writeln!(w, "  <deformable>");
    let _ = writeln!(
        w,
        "    <flex name=\"{FLEX_NAME}\" dim=\"2\" radius=\"0.0008\" group=\"3\" rgba=\"0.9 0.7 0.6 1\"\n      body=\"{}\"\n      vertex=\"{}\"\n      element=\"{}\">",
        bodies.join(" "),
        locals.join(" "),
        tris_text(&phys.tris)
    );
    let _ = writeln!(w, "      <edge damping=\"{}\"/>", num(sil.damping));
    let _ = writeln!(
        w,
        "      <elasticity young=\"{}\" poisson=\"{}\" thickness=\"{}\" elastic2d=\"{}\"/>",
        num(sil.young_pa),
        num(sil.poisson),
        num(sil.thickness_m),
        if sil.bending { "both" } else { "stretch" }
    );
    let _ = writeln!(
        w,
        "      <contact contype=\"0\" conaffinity=\"0\" selfcollide=\"none\"/>"
    );
    let _ = writeln!(w, "    </flex>");

    // The render skin, bound to the flex vertex bodies (pinned vertices ride the skull).
    let render = &meshes.render;
    let verts: Vec<String> = render.pos.iter().map(|&p| v3(p)).collect();
    let texcoord: Vec<String> = render
        .uv
        .iter()
        .map(|p| {
            let sx = (p[0] + s.half_width_m) / (2.0 * s.half_width_m);
            let ty = (s.top_m - p[1]) / (s.top_m - s.chin_m);
            format!("{} {}", num(sx), num(ty))
        })
        .collect();
    let _ = writeln!(
        w,
        "    <skin name=\"{SKIN_NAME}\" material=\"skin\" group=\"0\"\n      vertex=\"{}\"\n      texcoord=\"{}\"\n      face=\"{}\">",
        verts.join(" "),
        texcoord.join(" "),
        tris_text(&render.tris)
    );
    // Bones: one per body that holds skin (each free vertex, each pad, the jaw), in the order of
    // their first physics vertex, and the skull last. A held vertex's render neighbours move
    // with its holder as a rigid body.
    let mut bones: Vec<(String, [f64; 3])> = Vec::new();
    let bone_of: Vec<Option<usize>> = (0..nphys)
        .map(|i| {
            if holds.holder[i] == Holder::Skull {
                return None;
            }
            let (body, bind) = holder_body(i);
            Some(bones.iter().position(|b| b.0 == body).unwrap_or_else(|| {
                bones.push((body, bind));
                bones.len() - 1
            }))
        })
        .collect();
    bones.push((SKULL_BODY.to_string(), [0.0; 3]));
    let skull = bones.len() - 1;
    let bone_of: Vec<usize> = bone_of.into_iter().map(|b| b.unwrap_or(skull)).collect();
    let mut per_bone: Vec<Vec<(usize, f64)>> = vec![Vec::new(); bones.len()];
    for (rv, b) in meshes.binding.iter().enumerate() {
        for &(pv, wgt) in b {
            per_bone[bone_of[pv]].push((rv, wgt));
        }
    }
    for ((body, bind), list) in bones.iter().zip(per_bone.iter_mut()) {
        // Merge duplicate render vertices on a bone that several physics vertices share.
        list.sort_by_key(|&(rv, _)| rv);
        let mut merged: Vec<(usize, f64)> = Vec::new();
        for &(rv, wgt) in list.iter() {
            match merged.last_mut() {
                Some(last) if last.0 == rv => last.1 += wgt,
                _ => merged.push((rv, wgt)),
            }
        }
        if merged.is_empty() {
            continue;
        }
        let ids: Vec<String> = merged.iter().map(|p| p.0.to_string()).collect();
        let ws: Vec<String> = merged.iter().map(|p| num(p.1)).collect();
        let _ = writeln!(
            w,
            "      <bone body=\"{body}\" bindpos=\"{}\" bindquat=\"1 0 0 0\" vertid=\"{}\" vertweight=\"{}\"/>",
            v3(*bind),
            ids.join(" "),
            ws.join(" ")
        );
    }
    let _ = writeln!(w, "    </skin>\n  </deformable>");

    // Equalities: the yoked joints (pads and jaw hold their skin as bodies, see `holds`).
    let _ = writeln!(w, "  <equality>");
    let _ = writeln!(
        w,
        "    <joint name=\"yoke_tilt\" joint1=\"eye_r_pitch\" joint2=\"eye_l_pitch\" polycoef=\"0 1 0 0 0\"/>"
    );
    let _ = writeln!(
        w,
        "    <joint name=\"lids_upper\" joint1=\"lid_upper_r\" joint2=\"lid_upper_l\" polycoef=\"0 1 0 0 0\"/>"
    );
    let _ = writeln!(
        w,
        "    <joint name=\"lids_lower\" joint1=\"lid_lower_r\" joint2=\"lid_lower_l\" polycoef=\"0 1 0 0 0\"/>"
    );
    let _ = writeln!(w, "  </equality>");
    let _ = writeln!(w, "  <tendon>");
    let _ = writeln!(
        w,
        "    <fixed name=\"eyes_pan\">\n      <joint joint=\"eye_l_yaw\" coef=\"0.5\"/>\n      <joint joint=\"eye_r_yaw\" coef=\"0.5\"/>\n    </fixed>"
    );
    let _ = writeln!(
        w,
        "    <fixed name=\"eyes_vergence\">\n      <joint joint=\"eye_r_yaw\" coef=\"0.5\"/>\n      <joint joint=\"eye_l_yaw\" coef=\"-0.5\"/>\n    </fixed>"
    );
    // The soft tissue under each pad's skin (see `holds`): a spring on the pad's displacement
    // along each of its axes, with the jaw angle's arm for a pad on the jaw.
    for t in &holds.tendons {
        let a = &anchors[t.anchor];
        let mut joints: Vec<(String, f64)> = Vec::new();
        if t.axis == 0 {
            joints.push((a.actuator.clone(), 1.0));
            if sim.coupler_n_per_m.is_some() {
                joints.push((format!("{}_coupler", a.actuator), 1.0));
            }
        } else {
            joints.push((format!("{}_lateral{}", a.actuator, t.axis - 1), 1.0));
        }
        if a.mount == Mount::Jaw {
            joints.push(("jaw".to_string(), t.jaw_arm_m));
        }
        let _ = writeln!(
            w,
            "    <fixed name=\"tissue_{}_{}\" stiffness=\"{}\" springlength=\"0\">",
            a.actuator,
            ["pull", "across0", "across1"][t.axis],
            num(t.stiffness_n_per_m)
        );
        for (j, c) in joints {
            let _ = writeln!(w, "      <joint joint=\"{j}\" coef=\"{}\"/>", num(c));
        }
        let _ = writeln!(w, "    </fixed>");
    }
    let _ = writeln!(w, "  </tendon>");

    // Actuators, in the order of the actuator map.
    let _ = writeln!(w, "  <actuator>");
    for spec in ACTUATORS.iter() {
        let (target, kp) = match spec.name {
            "jaw_open" => ("joint=\"jaw\"".to_string(), sim.jaw_kp),
            "eyes_pan" => ("tendon=\"eyes_pan\"".to_string(), sim.rotary_kp),
            "eyes_vergence" => ("tendon=\"eyes_vergence\"".to_string(), sim.rotary_kp),
            "eyes_tilt" => ("joint=\"eye_l_pitch\"".to_string(), sim.rotary_kp),
            "upper_lids" => ("joint=\"lid_upper_l\"".to_string(), sim.rotary_kp),
            "lower_lids" => ("joint=\"lid_lower_l\"".to_string(), sim.rotary_kp),
            n if n.starts_with("neck_") || n == "head_nod" => {
                (format!("joint=\"{n}\""), sim.neck_kp)
            }
            n => (
                format!("joint=\"{n}\""),
                if spec.motion == Motion::Linear {
                    sim.linear_kp
                } else {
                    sim.rotary_kp
                },
            ),
        };
        let _ = writeln!(
            w,
            "    <position name=\"{}\" {target} kp=\"{}\" ctrlrange=\"{} {}\"/>",
            spec.name,
            num(kp),
            num(spec.min_si),
            num(spec.max_si)
        );
    }
    let _ = writeln!(w, "  </actuator>");
    let _ = writeln!(w, "</mujoco>");

    let landmarks = landmark_set(s, render, SKIN_NAME, [r_eye * 0.96, 0.0, 0.0]);
    let landmark_json =
        serde_json::to_string_pretty(&landmarks).map_err(|e| MjcfError::Invalid {
            field: "landmarks".into(),
            message: e.to_string(),
        })?;
    let files = vec![
        GeneratedFile {
            name: format!("{MODEL_NAME}.xml"),
            bytes: x.into_bytes(),
        },
        GeneratedFile {
            name: format!("{MODEL_NAME}.landmarks.json"),
            bytes: (landmark_json + "\n").into_bytes(),
        },
        GeneratedFile {
            name: tex_name,
            bytes: skin_texture(desc)?,
        },
    ];
    let mut h = Sha256::new();
    for f in &files {
        h.update(f.name.as_bytes());
        h.update((f.bytes.len() as u64).to_le_bytes());
        h.update(&f.bytes);
    }
    let model_hash = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok(GeneratedModel {
        files,
        landmarks,
        physics_vertices: nphys,
        render_vertices: render.uv.len(),
        model_hash,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upper_lids_cover_the_top_of_the_iris_at_neutral() {
        let d = Description::embedded();
        let r_eye = d.mechanics.eyeball_radius_m;
        let iris_r = r_eye * 0.48;
        let (upper, lower) = lid_rest_heights(&d.face);
        // Human norm: the upper lid covers 1-2 mm of the iris, the lower one reaches its rim.
        let covered = iris_r - upper;
        assert!(
            (0.001..0.0025).contains(&covered),
            "upper lid covers {:.2} mm of the iris",
            covered * 1e3
        );
        assert!(lower < -0.7 * iris_r, "lower lid at {:.2} mm", lower * 1e3);
    }

    #[test]
    fn cranium_stays_behind_the_eyes_and_the_face() {
        let d = Description::embedded();
        let s = &d.face;
        let inside_cranium = |p: [f64; 3]| {
            (0..3)
                .map(|k| ((p[k] - CRANIUM_POS_M[k]) / CRANIUM_SIZE_M[k]).powi(2))
                .sum::<f64>()
                < 1.0
        };
        let m = crate::face::build_meshes(&s.clone());
        for (p, uv) in m.render.pos.iter().zip(&m.render.uv) {
            // Under the hair at the top of the mask the two may meet; nowhere else.
            if uv[1] < HAIRLINE_V_M - 0.004 {
                assert!(!inside_cranium(*p), "skin at {uv:?} is inside the cranium");
            }
        }
        let [ecu, ecv] = s.eye_centre_m;
        let eye_x = s.depth(ecu, ecv) - d.mechanics.eyeball_inset_m;
        assert!(
            !inside_cranium([eye_x, ecu, ecv]),
            "eye centre inside the cranium"
        );
    }
}
