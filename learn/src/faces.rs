//! `facetwin faces generate`: a synthetic human-face set like the paper's: sample `(e, p, m)` of
//! the head model, build the mesh, render it with the twin's own MuJoCo scene and camera (so robot
//! and human images share one domain), and record image, 2D landmarks with visibility and the true
//! parameters. `--prototypes M` instead renders the seven prototypical expressions (neutral,
//! happy, sad, surprise, fear, anger, disgust; defined by their action units) on M morphologies:
//! the set on which Table I's CV is measured.
//!
//! Output folder: `faces.safetensors` (tensors below; images as a PNG byte blob with offsets),
//! `preview.png` (the first samples with their landmarks: green visible, red hidden).
//!
//! | tensor | dtype | shape | meaning |
//! |---|---|---|---|
//! | `shape` | F32 | N×S | morphology `m` (unit = one standard deviation) |
//! | `expression` | F32 | N×E | action units `e` (unit = a full AU; names in the metadata) |
//! | `pose` | F32 | N×6 | jaw, eye yaw, eye pitch, neck yaw, pitch, roll (rad) |
//! | `landmarks_px` | F32 | N×70×2 | 68 iBUG + 2 pupils in the image |
//! | `landmarks_visible` | U8 | N×70 | 1 = visible |
//! | `class` | U8 | N | prototype class (index into `classes`), 255 = random |
//! | `image_bytes`, `image_offsets` | U8, U64 | total, N+1 | PNG of sample i = bytes[off[i]..off[i+1]] |

use std::path::Path;

use crate::error::{Context, Result, bail};
use facetwin_models::expression_detail::ExpressionDetail;
use facetwin_models::head::{JOINT_EYE_LEFT, JOINT_EYE_RIGHT, JOINT_JAW};
use facetwin_models::{HeadModel, HeadParams, au_index, embedded};
use facetwin_recordings::{TensorData, write_safetensors};
use facetwin_sim::{FaceSim, HumanPose, RgbImage};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use facetwin_collect::generate::randomise::{self, RandomiseConfig};
use facetwin_collect::generate::sampler::{PURPOSE_LOOK, sample_rng};

/// A prototypical expression: its name, its action units with intensities, and a jaw angle (rad).
pub type Prototype = (&'static str, &'static [(&'static str, f64)], f64);

/// The seven prototypical expressions as action units (FACS / EMFACS recipes), and a jaw angle.
pub const PROTOTYPES: [Prototype; 7] = [
    ("neutral", &[], 0.0),
    ("happy", &[("AU6", 1.0), ("AU12", 1.0), ("AU25", 0.3)], 0.02),
    (
        "sad",
        &[("AU1", 1.0), ("AU4", 0.6), ("AU15", 1.0), ("AU17", 0.4)],
        0.0,
    ),
    (
        "surprise",
        &[
            ("AU1", 1.0),
            ("AU2", 1.0),
            ("AU5", 1.0),
            ("AU25", 0.6),
            ("AU26", 0.6),
        ],
        0.16,
    ),
    (
        "fear",
        &[
            ("AU1", 1.0),
            ("AU2", 0.8),
            ("AU4", 0.7),
            ("AU5", 1.0),
            ("AU7", 0.6),
            ("AU20", 1.0),
            ("AU25", 0.5),
        ],
        0.08,
    ),
    (
        "anger",
        &[
            ("AU4", 1.0),
            ("AU5", 0.6),
            ("AU7", 1.0),
            ("AU23", 1.0),
            ("AU24", 0.5),
        ],
        0.0,
    ),
    (
        "disgust",
        &[("AU9", 1.0), ("AU10", 1.0), ("AU15", 0.6), ("AU16", 0.4)],
        0.0,
    ),
];

/// One face to render.
struct Face {
    params: HeadParams,
    pose: HumanPose,
    class: u8,
}

fn random_face(model: &HeadModel, rng: &mut ChaCha8Rng) -> Face {
    let mut p = model.zero_params();
    for (x, sd) in p.shape.iter_mut().zip(&model.shape_sd) {
        *x = sd * facetwin_collect::generate::sampler::normal(rng).clamp(-2.5, 2.5);
    }
    for x in p.expression.iter_mut() {
        *x = if rng.random_bool(0.3) {
            rng.random_range(0.0..1.0)
        } else {
            0.0
        };
    }
    let pose = HumanPose {
        jaw_rad: if rng.random_bool(0.5) {
            rng.random_range(0.0..0.22)
        } else {
            0.0
        },
        eye_yaw_rad: rng.random_range(-0.3..0.3),
        eye_pitch_rad: rng.random_range(-0.2..0.2),
        neck_ypr_rad: [
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.15..0.15),
        ],
        mouth_offset_m: [0.0; 3],
        eye_offsets_m: [[0.0; 3]; 2],
    };
    Face {
        params: p,
        pose,
        class: 255,
    }
}

fn prototype_faces(model: &HeadModel, morphologies: usize, seed: u64) -> Result<Vec<Face>> {
    let mut out = Vec::new();
    for k in 0..morphologies {
        let mut rng = sample_rng(seed, 11, k as u64);
        let shape: Vec<f64> = model
            .shape_sd
            .iter()
            .map(|sd| sd * facetwin_collect::generate::sampler::normal(&mut rng).clamp(-2.5, 2.5))
            .collect();
        for (c, (_, aus, jaw)) in PROTOTYPES.iter().enumerate() {
            let mut p = model.zero_params();
            p.shape = shape.clone();
            for (au, v) in aus.iter() {
                let i = au_index(au).with_context(|| format!("prototype uses unknown {au}"))?;
                p.expression[i] = *v;
            }
            // A little head pose per image, as in photographs.
            let pose = HumanPose {
                jaw_rad: *jaw,
                neck_ypr_rad: [
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.08..0.08),
                    rng.random_range(-0.05..0.05),
                ],
                ..HumanPose::default()
            };
            out.push(Face {
                params: p,
                pose,
                class: c as u8,
            });
        }
    }
    Ok(out)
}

/// Options of `faces generate`.
pub struct FacesOptions<'a> {
    pub samples: usize,
    pub prototypes: Option<usize>,
    pub seed: u64,
    pub size: u32,
    pub randomise: &'a RandomiseConfig,
    /// Render the expressions' folds and bulges ([`ExpressionDetail`]); `false`: the head
    /// model's smooth skin alone.
    pub expression_detail: bool,
}

/// The head model's mean face, neutral and facing the camera, rendered as [`generate`] renders
/// its faces (default look): the framing around which every training face varies.
pub fn render_mean_neutral(twin_xml: &Path, size_px: u32) -> Result<RgbImage> {
    let model = embedded();
    let p = model.zero_params();
    let (verts, _, _) = model.vertices_and_landmarks(&p)?;
    let pose = HumanPose {
        mouth_offset_m: region_offset(&model, &p.shape, &mouth_vertices(&model)),
        ..HumanPose::default()
    };
    let mut sim = FaceSim::load_human_scene(twin_xml)?;
    sim.set_antialias_samples(0);
    sim.set_human_face(&verts, &pose)?;
    Ok(sim.render_rgb(size_px, size_px)?)
}

pub fn generate(twin_xml: &Path, out: &Path, opts: &FacesOptions) -> Result<()> {
    if opts.randomise.per_shard_model() {
        bail!(
            "faces: --randomise stiffness/anchors are properties of the robot, not of human faces"
        );
    }
    if opts.samples == 0 && opts.prototypes.is_none() {
        bail!("--samples must be at least 1");
    }
    if opts.prototypes == Some(0) {
        bail!("--prototypes needs at least 1 morphology");
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    let model = embedded();
    let faces: Vec<Face> = match opts.prototypes {
        Some(0) => bail!("--prototypes needs at least 1 morphology"),
        Some(m) => prototype_faces(&model, m, opts.seed)?,
        None => (0..opts.samples)
            .map(|i| random_face(&model, &mut sample_rng(opts.seed, 10, i as u64)))
            .collect(),
    };
    let mut sim = FaceSim::load_human_scene(twin_xml)?;
    sim.set_antialias_samples(0);
    let size = opts.size;
    let n = faces.len();
    let (s, e) = (model.shape_count(), model.expr_count());
    let mut shape = Vec::with_capacity(n * s * 4);
    let mut expr = Vec::with_capacity(n * e * 4);
    let mut pose = Vec::with_capacity(n * 6 * 4);
    let mut lm_px = Vec::with_capacity(n * 140 * 4);
    let mut lm_vis = Vec::with_capacity(n * 70);
    let mut class = Vec::with_capacity(n);
    let mut blob = Vec::new();
    let mut offsets: Vec<u8> = 0u64.to_le_bytes().to_vec();
    let mut preview: Vec<(RgbImage, Vec<[f64; 2]>, Vec<bool>)> = Vec::new();
    let f32s = |out: &mut Vec<u8>, v: &[f64]| {
        v.iter()
            .for_each(|x| out.extend_from_slice(&(*x as f32).to_le_bytes()))
    };
    let mouth = mouth_vertices(&model);
    let eye_regions = eye_vertices(&model);
    let detail = opts
        .expression_detail
        .then(|| ExpressionDetail::embedded(&model));
    let bar = indicatif::ProgressBar::new(n as u64);
    for (i, face) in faces.iter().enumerate() {
        let mut p = face.params.clone();
        p.pose.joints_aa_rad[JOINT_JAW] = [0.0, face.pose.jaw_rad, 0.0];
        let eyes = [0.0, face.pose.eye_pitch_rad, face.pose.eye_yaw_rad];
        p.pose.joints_aa_rad[JOINT_EYE_LEFT] = eyes;
        p.pose.joints_aa_rad[JOINT_EYE_RIGHT] = eyes;
        let (verts, l3, has) = model.vertices_and_landmarks(&p)?;
        let mut pose_h = face.pose;
        pose_h.mouth_offset_m = region_offset(&model, &face.params.shape, &mouth);
        pose_h.eye_offsets_m =
            [0, 1].map(|k| region_offset(&model, &face.params.shape, &eye_regions[k]));
        let look = randomise::draw_look(
            opts.randomise,
            &mut sample_rng(opts.seed, PURPOSE_LOOK, i as u64),
        );
        sim.set_appearance(&look.appearance)?;
        // The picture carries the expression's folds (the detail layer); the landmarks and
        // their visibility are the head model's.
        match &detail {
            Some(d) => sim.set_human_face(&d.apply(&verts, &face.params.expression), &pose_h)?,
            None => sim.set_human_face(&verts, &pose_h)?,
        }
        let mut img = sim.render_rgb(size, size)?;
        randomise::degrade(
            &mut img,
            look.blur_sigma_px,
            look.noise_sigma,
            &mut sample_rng(opts.seed, PURPOSE_LOOK ^ 0xff, i as u64),
        );
        let bytes = match look.jpeg_quality {
            Some(q) => randomise::encode_jpeg(&img, q)?,
            None => facetwin_sim::encode_png(&img)?,
        };
        // Landmarks through the (possibly moved) camera; visible when in the image and on a
        // triangle facing the camera.
        let cam = sim.camera(size, size);
        let mut px = Vec::with_capacity(70);
        let mut vis = Vec::with_capacity(70);
        for (k, q) in l3.iter().enumerate() {
            // The normal of the landmark's triangle; joint landmarks (pupils) face the camera.
            let normal = match &model.landmarks[k] {
                facetwin_models::LandmarkEmbedding::Mesh { face: f, .. } => {
                    let t = model.faces[*f].map(|x| verts[x as usize]);
                    let e1 = [t[1][0] - t[0][0], t[1][1] - t[0][1], t[1][2] - t[0][2]];
                    let e2 = [t[2][0] - t[0][0], t[2][1] - t[0][1], t[2][2] - t[0][2]];
                    [
                        e1[1] * e2[2] - e1[2] * e2[1],
                        e1[2] * e2[0] - e1[0] * e2[2],
                        e1[0] * e2[1] - e1[1] * e2[0],
                    ]
                }
                _ => [
                    cam.world_from_camera_pos[0] - q[0],
                    cam.world_from_camera_pos[1] - q[1],
                    cam.world_from_camera_pos[2] - q[2],
                ],
            };
            let (uv, seen) = cam.sees(*q, normal);
            px.push(uv);
            vis.push(has[k] && seen);
        }
        f32s(&mut shape, &face.params.shape);
        f32s(&mut expr, &face.params.expression);
        let pz = face.pose;
        f32s(
            &mut pose,
            &[
                pz.jaw_rad,
                pz.eye_yaw_rad,
                pz.eye_pitch_rad,
                pz.neck_ypr_rad[0],
                pz.neck_ypr_rad[1],
                pz.neck_ypr_rad[2],
            ],
        );
        f32s(
            &mut lm_px,
            &px.iter().flatten().copied().collect::<Vec<_>>(),
        );
        lm_vis.extend(vis.iter().map(|v| u8::from(*v)));
        class.push(face.class);
        blob.extend_from_slice(&bytes);
        offsets.extend_from_slice(&(blob.len() as u64).to_le_bytes());
        if preview.len() < 14 {
            preview.push((img, px, vis));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let nn = n as u64;
    let tensors = vec![
        TensorData {
            name: "shape".into(),
            dtype: "F32",
            shape: vec![nn, s as u64],
            data: shape,
        },
        TensorData {
            name: "expression".into(),
            dtype: "F32",
            shape: vec![nn, e as u64],
            data: expr,
        },
        TensorData {
            name: "pose".into(),
            dtype: "F32",
            shape: vec![nn, 6],
            data: pose,
        },
        TensorData {
            name: "landmarks_px".into(),
            dtype: "F32",
            shape: vec![nn, 70, 2],
            data: lm_px,
        },
        TensorData {
            name: "landmarks_visible".into(),
            dtype: "U8",
            shape: vec![nn, 70],
            data: lm_vis,
        },
        TensorData {
            name: "class".into(),
            dtype: "U8",
            shape: vec![nn],
            data: class,
        },
        TensorData {
            name: "image_offsets".into(),
            dtype: "U64",
            shape: vec![nn + 1],
            data: offsets,
        },
        TensorData {
            name: "image_bytes".into(),
            dtype: "U8",
            shape: vec![blob.len() as u64],
            data: blob,
        },
    ];
    let mut meta = serde_json::Map::new();
    meta.insert("format".into(), "facetwin-faces-1".into());
    meta.insert("head_model".into(), model.name.clone().into());
    meta.insert("expression_names".into(), model.expr_names.join(",").into());
    meta.insert("shape_names".into(), model.shape_names.join(",").into());
    meta.insert(
        "pose_names".into(),
        "jaw_rad,eye_yaw_rad,eye_pitch_rad,neck_yaw_rad,neck_pitch_rad,neck_roll_rad".into(),
    );
    meta.insert(
        "classes".into(),
        PROTOTYPES
            .iter()
            .map(|p| p.0)
            .collect::<Vec<_>>()
            .join(",")
            .into(),
    );
    meta.insert("seed".into(), opts.seed.to_string().into());
    meta.insert("image_size_px".into(), size.to_string().into());
    meta.insert(
        "randomise".into(),
        serde_json::to_string(opts.randomise)?.into(),
    );
    meta.insert(
        "expression_detail".into(),
        opts.expression_detail.to_string().into(),
    );
    let path = out.join("faces.safetensors");
    let bytes = write_safetensors(&path, &tensors, &meta)?;
    let sheet = crate::plot::landmark_sheet(&preview, 7)?;
    let sheet_path = out.join("preview.png");
    std::fs::write(&sheet_path, facetwin_sim::encode_png(&sheet)?)
        .with_context(|| format!("cannot write {}", sheet_path.display()))?;
    println!(
        "wrote {} ({n} faces, {:.1} MiB) and {}",
        path.display(),
        bytes as f64 / 1048576.0,
        sheet_path.display()
    );
    Ok(())
}

/// The template vertices around the lips (within the mouth's width, ±1 cm of the lip line).
fn mouth_vertices(model: &HeadModel) -> Vec<usize> {
    let lm = model
        .landmarks_3d(&model.zero_params())
        .map(|(l, _)| l)
        .unwrap_or_default();
    let (Some(left), Some(right)) = (lm.get(54), lm.get(48)) else {
        return Vec::new();
    };
    let mid_z = 0.5 * (left[2] + right[2]);
    let half_w = 0.5 * (left[1] - right[1]).abs();
    model
        .template_m
        .iter()
        .enumerate()
        .filter(|(_, p)| p[1].abs() < half_w && (p[2] - mid_z).abs() < 0.01)
        .map(|(i, _)| i)
        .collect()
}

/// The template vertices of each eye's fissure (the face's left eye, then its right): within
/// 6 mm of the centre of its six iBUG landmarks (42-47 and 36-41).
fn eye_vertices(model: &HeadModel) -> [Vec<usize>; 2] {
    let lm = model
        .landmarks_3d(&model.zero_params())
        .map(|(l, _)| l)
        .unwrap_or_default();
    let around = |range: std::ops::Range<usize>| -> Vec<usize> {
        let pts: Vec<[f64; 3]> = range.filter_map(|k| lm.get(k).copied()).collect();
        if pts.is_empty() {
            return Vec::new();
        }
        let c = [0, 1, 2].map(|d| pts.iter().map(|p| p[d]).sum::<f64>() / pts.len() as f64);
        model
            .template_m
            .iter()
            .enumerate()
            .filter(|(_, p)| (p[1] - c[1]).hypot(p[2] - c[2]) < 0.006)
            .map(|(i, _)| i)
            .collect()
    };
    [around(42..48), around(36..42)]
}

/// Mean displacement of a region's vertices (the mouth's, an eye's) by the morphology `shape` (its
/// blend shapes only).
fn region_offset(model: &HeadModel, shape: &[f64], region: &[usize]) -> [f64; 3] {
    if region.is_empty() {
        return [0.0; 3];
    }
    let mut o = [0.0; 3];
    for &i in region {
        for (d, od) in o.iter_mut().enumerate() {
            *od += shape
                .iter()
                .enumerate()
                .map(|(j, m)| model.shape_dirs[(3 * i + d, j)] * m)
                .sum::<f64>();
        }
    }
    o.map(|x| x / region.len() as f64)
}
