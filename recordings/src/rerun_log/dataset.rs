//! The dataset layout (`generate --rerun`, `view`): [`RerunLogger::log_static`] and
//! [`RerunLogger::log_sample`], with what they log beyond the names of `names.rs`: the readme, the
//! actuator table, the world axes, the landmark annotation context (the 70 points' names, the
//! iBUG-68 contours) and the points' colours, the shape checks of a sample and the skin's vertex
//! normals. The `rerun_log` module docs give the layout entity by entity.

use facetwin_mjcf::landmarks::{LANDMARK_COUNT, landmark_params};
use facetwin_mjcf::{ACTUATOR_COUNT, ACTUATORS, Description};
use rerun::datatypes::{ChannelDatatype, ClassDescription, KeypointPair, Quaternion, Rgba32};
use rerun::{
    AnnotationContext, Clear, DepthImage, EncodedImage, Mesh3D, Pinhole, Points2D, Points3D,
    Scalars, TextDocument, TextLog, TimeCell, Transform3D, ViewCoordinates,
};

use super::actuator_series::{log_actuator_series, log_actuators};
use super::blueprint;
use super::logger::{RerunLogger, bad, rerun_err};
use super::names::{TIMELINE_SAMPLE, TIMELINE_SIM_TIME, path2, paths};
use crate::error::Result;
use crate::sample::{Sample, SampleStatus};

/// Colour of a landmark the camera sees.
const VISIBLE_COLOR: Rgba32 = Rgba32::from_rgb(0x30, 0xe0, 0x60);
/// Colour of a landmark hidden from the camera (occluded or outside the image).
const HIDDEN_COLOR: Rgba32 = Rgba32::from_rgb(0x90, 0x90, 0x90);
/// Landmark point radii: pixels in the image, metres in the world.
const LANDMARK_RADIUS_PX: f32 = 2.0;
const LANDMARK_RADIUS_M: f32 = 0.0015;
/// Class id of the landmark scheme in the annotation context.
const LANDMARK_CLASS_ID: u16 = 0;

impl RerunLogger {
    /// Logs the static data, once: the layout readme, the actuator table and series names, the
    /// world axes, the landmark annotation context, the skin topology (`skin_faces`:
    /// triangle indices into the render-skin vertices of [`Sample::skin_vertices_m`]; pass an
    /// empty slice when the dataset has no skin) and the layout, with plots of the `varied`
    /// actuators (the dataset's `sampler.vary`; empty: the 23 facial ones, the default).
    ///
    /// Calling it again logs the static data again (the latest wins in the viewer) but keeps the
    /// first topology for the normals.
    pub fn log_static(&self, skin_faces: &[[u32; 3]], varied: &[&str]) -> Result<()> {
        let rec = &self.rec;
        let err = |e| rerun_err("log_static", e);
        rec.log_static(paths::README, &TextDocument::from_markdown(README_MARKDOWN))
            .map_err(err)?;
        rec.log_static(
            paths::ACTUATORS,
            &TextDocument::from_markdown(actuator_table()),
        )
        .map_err(err)?;
        rec.log_static(paths::WORLD, &world_view_coordinates())
            .map_err(err)?;
        rec.log_static(paths::WORLD, &landmark_annotation_context())
            .map_err(err)?;
        log_actuator_series(rec).map_err(err)?;
        let facial: Vec<&str> = ACTUATORS
            .iter()
            .filter(|a| a.is_facial())
            .map(|a| a.name)
            .collect();
        let plotted = if varied.is_empty() { &facial } else { varied };
        blueprint::send(&self.rec, &blueprint::dataset_blueprint(plotted))?;
        if !skin_faces.is_empty() {
            rec.log_static(
                paths::SKIN,
                &Mesh3D::update_fields().with_triangle_indices(skin_faces.iter().copied()),
            )
            .map_err(err)?;
            // First topology wins; a second call with other faces cannot change the normals.
            let _ = self.skin_faces.set(skin_faces.to_vec());
        }
        Ok(())
    }

    /// Logs one sample at `sample = sample.index`, `sim_time = sample.time_ns` (module docs
    /// for what goes where). Observations that are absent (diverged sample: empty image, no
    /// landmarks, no skin, no depth) are cleared at this time; the status, settle figures and
    /// commands are always logged.
    ///
    /// Errors: [`RecordingsError::BadSample`] for a sample whose shape does not fit (32
    /// commands; 32 or no positions; landmark arrays of one length; depth of `width × height`;
    /// image format `png` or `jpeg`; skin vertices before [`RerunLogger::log_static`] had skin
    /// faces, or faces indexing past the vertices); [`RecordingsError::Rerun`] when the SDK
    /// refuses the data.
    pub fn log_sample(&self, sample: &Sample) -> Result<()> {
        let idx = sample.index;
        check_shape(sample)?;
        let rec = &self.rec;
        let err = |e| rerun_err(&format!("sample {idx}"), e);

        let sim_time_ns = i64::try_from(sample.time_ns)
            .map_err(|_| bad(idx, "time_ns", "< 2^63", sample.time_ns))?;
        let sequence = i64::try_from(idx).map_err(|_| bad(idx, "index", "< 2^63", idx))?;
        rec.set_time(TIMELINE_SAMPLE, TimeCell::from_sequence(sequence));
        rec.set_time(
            TIMELINE_SIM_TIME,
            TimeCell::from_duration_nanos(sim_time_ns),
        );

        // Camera: pose and intrinsics (known even for a diverged sample).
        let t = sample.world_from_camera_translation_m.map(|v| v as f32);
        let q = sample.world_from_camera_rotation_xyzw.map(|v| v as f32);
        rec.log(
            paths::CAMERA,
            &Transform3D::from_translation_rotation(t, Quaternion::from_xyzw(q)),
        )
        .map_err(err)?;
        let c = &sample.camera;
        let pinhole = Pinhole::from_focal_length_and_resolution(
            [c.fx_px as f32, c.fy_px as f32],
            [c.width_px as f32, c.height_px as f32],
        )
        .with_principal_point([c.cx_px as f32, c.cy_px as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF);
        rec.log(paths::CAMERA, &pinhole).map_err(err)?;

        // Image.
        if sample.image.is_empty() {
            rec.log(paths::IMAGE, &Clear::flat()).map_err(err)?;
        } else {
            let media_type = match sample.image_format.as_str() {
                "png" => rerun::MediaType::png(),
                "jpeg" | "jpg" => rerun::MediaType::jpeg(),
                other => return Err(bad(idx, "image_format", "png or jpeg", other)),
            };
            let image = EncodedImage::new(sample.image.clone()).with_media_type(media_type);
            rec.log(paths::IMAGE, &image).map_err(err)?;
        }

        // Landmarks, 2D on the image and 3D in the world.
        if sample.landmarks_px.is_empty() {
            rec.log(paths::LANDMARKS_2D, &Clear::flat()).map_err(err)?;
            rec.log(paths::LANDMARKS_3D, &Clear::flat()).map_err(err)?;
        } else {
            let colors: Vec<Rgba32> = sample
                .landmarks_visible
                .iter()
                .map(|&v| if v { VISIBLE_COLOR } else { HIDDEN_COLOR })
                .collect();
            let keypoints: Vec<u16> = (0..sample.landmarks_px.len()).map(|i| i as u16).collect();
            let px = sample
                .landmarks_px
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32]);
            let points2d = Points2D::new(px)
                .with_colors(colors.iter().copied())
                .with_radii([LANDMARK_RADIUS_PX])
                .with_class_ids([LANDMARK_CLASS_ID])
                .with_keypoint_ids(keypoints.iter().copied());
            rec.log(paths::LANDMARKS_2D, &points2d).map_err(err)?;
            let world = sample.landmarks_world_m.iter().map(|p| p.map(|v| v as f32));
            let points3d = Points3D::new(world)
                .with_colors(colors)
                .with_radii([LANDMARK_RADIUS_M])
                .with_class_ids([LANDMARK_CLASS_ID])
                .with_keypoint_ids(keypoints);
            rec.log(paths::LANDMARKS_3D, &points3d).map_err(err)?;
        }

        // Depth.
        match &sample.depth_m {
            Some(depth) => {
                let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
                let image = DepthImage::from_data_type_and_bytes(
                    bytes,
                    [c.width_px, c.height_px],
                    ChannelDatatype::F32,
                )
                .with_meter(1.0);
                rec.log(paths::DEPTH, &image).map_err(err)?;
                self.had_depth
                    .store(true, std::sync::atomic::Ordering::Relaxed);
            }
            // Cleared only once a depth image was logged: no empty depth entity in datasets without.
            None if self.had_depth.load(std::sync::atomic::Ordering::Relaxed) => {
                rec.log(paths::DEPTH, &Clear::flat()).map_err(err)?
            }
            None => {}
        }

        // Skin: per-sample positions and normals over the static topology.
        match &sample.skin_vertices_m {
            Some(vertices) => {
                let faces = self.skin_faces.get().ok_or_else(|| {
                    bad(
                        idx,
                        "skin faces",
                        "log_static called with the skin topology first",
                        "none logged",
                    )
                })?;
                let normals = vertex_normals(vertices, faces).ok_or_else(|| {
                    bad(
                        idx,
                        "skin_vertices_m",
                        "more vertices than the faces index",
                        vertices.len(),
                    )
                })?;
                let mesh = Mesh3D::update_fields()
                    .with_vertex_positions(vertices.iter().copied())
                    .with_vertex_normals(normals);
                rec.log(paths::SKIN, &mesh).map_err(err)?;
            }
            // A flat clear leaves the static topology alone (static data is never cleared).
            None => rec.log(paths::SKIN, &Clear::flat()).map_err(err)?,
        }

        // Commands, positions, settle figures, status.
        log_actuators(rec, &sample.command, &sample.positions_si).map_err(err)?;
        rec.log(
            paths::SETTLE_STEPS,
            &Scalars::single(f64::from(sample.settle_steps)),
        )
        .map_err(err)?;
        rec.log(paths::SETTLE_MAX_SPEED, &Scalars::single(sample.max_speed))
            .map_err(err)?;
        let (level, code) = match sample.status {
            SampleStatus::Ok => (rerun::TextLogLevel::INFO, 0.0),
            SampleStatus::NotSettled => (rerun::TextLogLevel::WARN, 1.0),
            SampleStatus::Diverged => (rerun::TextLogLevel::ERROR, 2.0),
            SampleStatus::Safety => (rerun::TextLogLevel::ERROR, 3.0),
        };
        let text = format!(
            "sample {idx}: {} (seed {}, {} settle steps, max speed {:.3e} SI/s, model {})",
            sample.status.as_str(),
            sample.seed,
            sample.settle_steps,
            sample.max_speed,
            sample.model_hash
        );
        rec.log(paths::STATUS, &TextLog::new(text).with_level(level))
            .map_err(err)?;
        rec.log(paths::STATUS_CODE, &Scalars::single(code))
            .map_err(err)?;
        for (name, &v) in &sample.randomisation {
            rec.log(path2(paths::RANDOMISATION, name), &Scalars::single(v))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// The shape checks of [`RerunLogger::log_sample`], before anything is logged.
fn check_shape(s: &Sample) -> Result<()> {
    let idx = s.index;
    if s.command.len() != ACTUATOR_COUNT {
        return Err(bad(
            idx,
            "command",
            ACTUATOR_COUNT.to_string(),
            s.command.len(),
        ));
    }
    if !s.positions_si.is_empty() && s.positions_si.len() != ACTUATOR_COUNT {
        return Err(bad(
            idx,
            "positions_si",
            format!("{ACTUATOR_COUNT} or 0"),
            s.positions_si.len(),
        ));
    }
    let n = s.landmarks_px.len();
    if s.landmarks_world_m.len() != n || s.landmarks_visible.len() != n {
        return Err(bad(
            idx,
            "landmarks_world_m/landmarks_visible",
            format!("{n} each (as landmarks_px)"),
            format!(
                "{}/{}",
                s.landmarks_world_m.len(),
                s.landmarks_visible.len()
            ),
        ));
    }
    if n > usize::from(u16::MAX) {
        return Err(bad(idx, "landmarks_px", "at most 65535", n));
    }
    if let Some(d) = &s.depth_m {
        let expected = s.camera.width_px as usize * s.camera.height_px as usize;
        if d.len() != expected {
            return Err(bad(
                idx,
                "depth_m",
                format!("{expected} (width × height)"),
                d.len(),
            ));
        }
    }
    Ok(())
}

/// Area-weighted vertex normals; `None` when a face indexes past the vertices.
fn vertex_normals(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Option<Vec<[f32; 3]>> {
    let mut normals = vec![[0.0f32; 3]; vertices.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| i as usize);
        let (pa, pb, pc) = (vertices.get(a)?, vertices.get(b)?, vertices.get(c)?);
        let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
        let v = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for i in [a, b, c] {
            for k in 0..3 {
                normals[i][k] += n[k];
            }
        }
    }
    for n in &mut normals {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 && len.is_finite() {
            for x in n.iter_mut() {
                *x /= len;
            }
        }
    }
    Some(normals)
}

fn actuator_table() -> String {
    let mut s = String::from("# Actuators\n\n| index | name | SI unit |\n|---|---|---|\n");
    for a in ACTUATORS.iter() {
        s.push_str(&format!(
            "| {} | `{}` | {} |\n",
            a.index,
            a.name,
            a.motion.unit()
        ));
    }
    s
}

/// Landmark names: the scheme's names (they do not depend on the face shape) plus the pupils.
fn landmark_names() -> Vec<String> {
    let mut names: Vec<String> = landmark_params(&Description::default().face)
        .into_iter()
        .map(|p| p.2)
        .collect();
    names.push("pupil_right".into());
    names.push("pupil_left".into());
    if names.len() != LANDMARK_COUNT {
        names = (0..LANDMARK_COUNT)
            .map(|i| format!("landmark_{i}"))
            .collect();
    }
    names
}

/// The iBUG-68 contours: open polylines and closed loops, as index ranges.
fn landmark_connections() -> Vec<KeypointPair> {
    let open = [(0u16, 16u16), (17, 21), (22, 26), (27, 30), (31, 35)];
    let closed = [(36u16, 41u16), (42, 47), (48, 59), (60, 67)];
    let mut pairs = Vec::new();
    for (a, b) in open.into_iter().chain(closed) {
        pairs.extend((a..b).map(|i| KeypointPair::from((i, i + 1))));
    }
    for (a, b) in closed {
        pairs.push(KeypointPair::from((b, a)));
    }
    pairs
}

fn landmark_annotation_context() -> AnnotationContext {
    let names = landmark_names();
    let class = ClassDescription {
        info: (LANDMARK_CLASS_ID, "landmarks").into(),
        keypoint_annotations: names
            .iter()
            .enumerate()
            .map(|(i, n)| (i as u16, n.as_str()).into())
            .collect(),
        keypoint_connections: landmark_connections(),
    };
    AnnotationContext::new([class])
}

/// How the viewer reads the world (skull) frame. The face looks along +x, with its left at +y and up at +z.
/// Rerun places a 3D view's default eye behind the scene along the frame's "forward" axis, looking forward
/// (`re_view_spatial`'s eye fallback, 0.36). Labelled FLU, the skull's own forward, the default eye sat
/// behind the skin and showed the inside of the mask. Labelled as a person facing the robot sees the
/// frame (x toward them = back, y to their right, z up: BRU), the default eye looks at the face from the
/// front. The axes and the data are the same, only their labels differ.
pub fn world_view_coordinates() -> ViewCoordinates {
    ViewCoordinates::BRU()
}

const README_MARKDOWN: &str = "# facetwin recording

Timelines: `sample` (sample index) and `sim_time` (simulation time). No wall-clock time.

| entity | what |
|---|---|
| `world` | skull frame, x out of the face, y to the face's left, z up (m); the 3D view looks at the face from the front |
| `world/camera` | camera pose and pinhole (OpenCV axes) |
| `world/camera/image` | rendered image |
| `world/camera/image/landmarks` | 2D landmarks (green visible, grey hidden) |
| `world/camera/depth` | depth image (m) |
| `world/landmarks` | 3D landmarks (m) |
| `world/skin` | render skin mesh (m) |
| `commands/<actuator>` | normalised command |
| `positions/<actuator>` | position reached (m or rad) |
| `settle/steps`, `settle/max_speed_si_per_s` | settle figures |
| `status`, `status/code` | ok / not_settled / diverged (0 / 1 / 2) |
| `randomisation/<parameter>` | domain randomisation |
";
