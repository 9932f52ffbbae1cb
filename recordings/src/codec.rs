//! A [`Sample`] as MCAP messages, and back.
//!
//! Every sample becomes these messages, written consecutively in this order (the order is part
//! of the format: the reader relies on `/facetwin/sample` coming first):
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/facetwin/sample` | `facetwin.Sample` | all scalar data, command, positions, landmarks (f64, exact), randomisation, model hash, camera intrinsics and pose, which optional messages follow |
//! | `/tf` | `foxglove.FrameTransform` | parent `world`, child `camera` |
//! | `/camera/calibration` | `foxglove.CameraCalibration` | frame `camera`, K/R/P, `plumb_bob` with zero distortion |
//! | `/camera/image` | `foxglove.CompressedImage` | frame `camera`, PNG/JPEG bytes (absent when the image is empty) |
//! | `/camera/landmarks2d` | `foxglove.ImageAnnotations` | the 70 landmarks as points (green visible, red hidden) |
//! | `/face/landmarks3d` | `foxglove.PointCloud` | frame `world`, float32 x/y/z (for viewing; exact values are in `/facetwin/sample`) |
//! | `/camera/depth` | `foxglove.RawImage` | optional, `32FC1`, metres, row-major |
//! | `/face/skin` | `foxglove.PointCloud` | optional, frame `world`, float32 x/y/z render-skin vertices |
//!
//! **Times and sequence numbers:** every message of sample `i` has
//! `log_time = publish_time = Sample::time_ns` and `sequence = i mod 2^32` (the low 32 bits of
//! the sample index; the MCAP field is 32-bit). Messages of one sample are thus recognisable by
//! their sequence number, and per topic the sequence grows by one per sample.
//!
//! Decoding ([`Assembler`]) checks that each topic has the expected schema name, that the
//! optional messages announced by `/facetwin/sample` are there, and that every message carries
//! its sample's sequence number and time; anything else is [`RecordingsError::Corrupt`].

use std::path::{Path, PathBuf};

use prost::Message as _;

use crate::error::{RecordingsError, Result};
use crate::proto::{self, ProtoSchema, facetwin as pb, foxglove as fg};
use crate::sample::{CameraIntrinsics, Sample, SampleStatus};

/// Frame ids (Foxglove frame names).
pub const FRAME_WORLD: &str = "world";
pub const FRAME_CAMERA: &str = "camera";

/// The channels of a shard, in the order their messages are written for each sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Topic {
    Sample,
    Tf,
    Calibration,
    Image,
    Landmarks2d,
    Landmarks3d,
    Depth,
    Skin,
}

impl Topic {
    pub const ALL: [Topic; 8] = [
        Topic::Sample,
        Topic::Tf,
        Topic::Calibration,
        Topic::Image,
        Topic::Landmarks2d,
        Topic::Landmarks3d,
        Topic::Depth,
        Topic::Skin,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Sample => "/facetwin/sample",
            Topic::Tf => "/tf",
            Topic::Calibration => "/camera/calibration",
            Topic::Image => "/camera/image",
            Topic::Landmarks2d => "/camera/landmarks2d",
            Topic::Landmarks3d => "/face/landmarks3d",
            Topic::Depth => "/camera/depth",
            Topic::Skin => "/face/skin",
        }
    }

    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Fully qualified protobuf message name of the topic's schema (checked on every message read,
    /// so it is a plain match, not built from the schema).
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Sample => "facetwin.Sample",
            Topic::Tf => "foxglove.FrameTransform",
            Topic::Calibration => "foxglove.CameraCalibration",
            Topic::Image => "foxglove.CompressedImage",
            Topic::Landmarks2d => "foxglove.ImageAnnotations",
            Topic::Landmarks3d | Topic::Skin => "foxglove.PointCloud",
            Topic::Depth => "foxglove.RawImage",
        }
    }

    /// The schema record written once per shard: [`Topic::schema_name`] and the serialised
    /// descriptors.
    pub fn schema(self) -> ProtoSchema {
        use proto::foxglove::descriptors as fg;
        let data = match self {
            Topic::Sample => proto::facetwin::file_descriptor_set(),
            Topic::Tf => fg::FRAME_TRANSFORM.to_vec(),
            Topic::Calibration => fg::CAMERA_CALIBRATION.to_vec(),
            Topic::Image => fg::COMPRESSED_IMAGE.to_vec(),
            Topic::Landmarks2d => fg::IMAGE_ANNOTATIONS.to_vec(),
            Topic::Landmarks3d | Topic::Skin => fg::POINT_CLOUD.to_vec(),
            Topic::Depth => fg::RAW_IMAGE.to_vec(),
        };
        ProtoSchema {
            name: self.schema_name(),
            data,
        }
    }

    pub(crate) fn slot(self) -> usize {
        self as usize
    }
}

/// MCAP sequence number of every message of sample `index`.
pub fn sequence_of(index: u64) -> u32 {
    (index & 0xffff_ffff) as u32
}

fn status_to_pb(s: SampleStatus) -> i32 {
    match s {
        SampleStatus::Ok => pb::STATUS_OK,
        SampleStatus::Diverged => pb::STATUS_DIVERGED,
        SampleStatus::NotSettled => pb::STATUS_NOT_SETTLED,
        SampleStatus::Safety => pb::STATUS_SAFETY,
    }
}

fn status_from_pb(v: i32) -> Option<SampleStatus> {
    match v {
        pb::STATUS_OK => Some(SampleStatus::Ok),
        pb::STATUS_DIVERGED => Some(SampleStatus::Diverged),
        pb::STATUS_NOT_SETTLED => Some(SampleStatus::NotSettled),
        pb::STATUS_SAFETY => Some(SampleStatus::Safety),
        _ => None,
    }
}

fn xyz_f32_cloud(
    timestamp: fg::Timestamp,
    points: impl Iterator<Item = [f32; 3]>,
) -> fg::PointCloud {
    let mut data = Vec::new();
    for p in points {
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| fg::PackedElementField {
        name: name.to_string(),
        offset,
        r#type: fg::NUMERIC_TYPE_FLOAT32,
    };
    fg::PointCloud {
        timestamp: Some(timestamp),
        frame_id: FRAME_WORLD.to_string(),
        pose: Some(fg::Pose {
            position: Some(fg::Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            orientation: Some(fg::Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
        point_stride: 12,
        fields: vec![field("x", 0), field("y", 4), field("z", 8)],
        data,
    }
}

/// The project message of a sample (no image, depth or skin).
pub fn sample_message(s: &Sample) -> pb::Sample {
    pb::Sample {
        seed: s.seed,
        index: s.index,
        time_ns: s.time_ns,
        status: status_to_pb(s.status),
        settle_steps: s.settle_steps,
        max_speed: s.max_speed,
        command: s.command.clone(),
        positions_si: s.positions_si.clone(),
        positions_steps: s.positions_steps.clone(),
        landmarks_px: s.landmarks_px.iter().flatten().copied().collect(),
        landmarks_world_m: s.landmarks_world_m.iter().flatten().copied().collect(),
        landmarks_visible: s.landmarks_visible.clone(),
        randomisation: s.randomisation.clone(),
        model_hash: s.model_hash.clone(),
        image_format: s.image_format.clone(),
        camera: Some(pb::CameraIntrinsics {
            width_px: s.camera.width_px,
            height_px: s.camera.height_px,
            fx_px: s.camera.fx_px,
            fy_px: s.camera.fy_px,
            cx_px: s.camera.cx_px,
            cy_px: s.camera.cy_px,
        }),
        world_from_camera_translation_m: s.world_from_camera_translation_m.to_vec(),
        world_from_camera_rotation_xyzw: s.world_from_camera_rotation_xyzw.to_vec(),
        has_image: !s.image.is_empty(),
        has_depth: s.depth_m.is_some(),
        has_skin: s.skin_vertices_m.is_some(),
        safety_events: s.safety_events.clone(),
    }
}

/// All messages of a sample, in write order, as (topic, protobuf bytes). The sample must be
/// valid ([`Sample::validate`]).
pub fn encode_sample(s: &Sample) -> Vec<(Topic, Vec<u8>)> {
    let ts = fg::Timestamp::from_ns(s.time_ns);
    let c = &s.camera;
    let mut out = Vec::with_capacity(Topic::ALL.len());
    out.push((Topic::Sample, proto::encode(&sample_message(s))));
    let [tx, ty, tz] = s.world_from_camera_translation_m;
    let [qx, qy, qz, qw] = s.world_from_camera_rotation_xyzw;
    out.push((
        Topic::Tf,
        proto::encode(&fg::FrameTransform {
            timestamp: Some(ts),
            parent_frame_id: FRAME_WORLD.to_string(),
            child_frame_id: FRAME_CAMERA.to_string(),
            translation: Some(fg::Vector3 {
                x: tx,
                y: ty,
                z: tz,
            }),
            rotation: Some(fg::Quaternion {
                x: qx,
                y: qy,
                z: qz,
                w: qw,
            }),
        }),
    ));
    out.push((
        Topic::Calibration,
        proto::encode(&fg::CameraCalibration {
            timestamp: Some(ts),
            frame_id: FRAME_CAMERA.to_string(),
            width: c.width_px,
            height: c.height_px,
            distortion_model: "plumb_bob".to_string(),
            d: vec![0.0; 5],
            k: vec![c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        }),
    ));
    if !s.image.is_empty() {
        out.push((
            Topic::Image,
            proto::encode(&fg::CompressedImage {
                timestamp: Some(ts),
                frame_id: FRAME_CAMERA.to_string(),
                data: s.image.clone(),
                format: s.image_format.clone(),
            }),
        ));
    }
    let green = fg::Color {
        r: 0.1,
        g: 0.9,
        b: 0.2,
        a: 1.0,
    };
    let red = fg::Color {
        r: 0.95,
        g: 0.15,
        b: 0.1,
        a: 1.0,
    };
    out.push((
        Topic::Landmarks2d,
        proto::encode(&fg::ImageAnnotations {
            points: vec![fg::PointsAnnotation {
                timestamp: Some(ts),
                r#type: fg::POINTS_ANNOTATION_TYPE_POINTS,
                points: s
                    .landmarks_px
                    .iter()
                    .map(|&[x, y]| fg::Point2 { x, y })
                    .collect(),
                outline_color: Some(green),
                outline_colors: s
                    .landmarks_visible
                    .iter()
                    .map(|&v| if v { green } else { red })
                    .collect(),
                fill_color: Some(green),
                thickness: 4.0,
            }],
        }),
    ));
    out.push((
        Topic::Landmarks3d,
        proto::encode(&xyz_f32_cloud(
            ts,
            s.landmarks_world_m
                .iter()
                .map(|&[x, y, z]| [x as f32, y as f32, z as f32]),
        )),
    ));
    if let Some(depth) = &s.depth_m {
        let mut data = Vec::with_capacity(depth.len() * 4);
        for d in depth {
            data.extend_from_slice(&d.to_le_bytes());
        }
        out.push((
            Topic::Depth,
            proto::encode(&fg::RawImage {
                timestamp: Some(ts),
                frame_id: FRAME_CAMERA.to_string(),
                width: c.width_px,
                height: c.height_px,
                encoding: "32FC1".to_string(),
                step: c.width_px * 4,
                data,
            }),
        ));
    }
    if let Some(skin) = &s.skin_vertices_m {
        out.push((
            Topic::Skin,
            proto::encode(&xyz_f32_cloud(ts, skin.iter().copied())),
        ));
    }
    out
}

/// A sample read back, with what its `/facetwin/sample` message announced.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleMeta {
    /// The sample; in a metadata-only read `image` is empty and `depth_m`/`skin_vertices_m`
    /// are `None` whatever the flags say.
    pub sample: Sample,
    pub has_image: bool,
    pub has_depth: bool,
    pub has_skin: bool,
}

fn corrupt(path: &Path, what: impl Into<String>) -> RecordingsError {
    RecordingsError::Corrupt {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Decodes a `facetwin.Sample` message.
pub fn decode_sample_message(path: &Path, data: &[u8]) -> Result<SampleMeta> {
    let m = pb::Sample::decode(data).map_err(|e| corrupt(path, format!("facetwin.Sample: {e}")))?;
    let ctx = |what: &str| format!("sample {}: {what}", m.index);
    let status = status_from_pb(m.status)
        .ok_or_else(|| corrupt(path, ctx(&format!("unknown status {}", m.status))))?;
    if m.landmarks_px.len() % 2 != 0 || m.landmarks_world_m.len() % 3 != 0 {
        return Err(corrupt(path, ctx("landmark arrays are not whole points")));
    }
    let t: [f64; 3] = m
        .world_from_camera_translation_m
        .as_slice()
        .try_into()
        .map_err(|_| corrupt(path, ctx("camera translation is not 3 values")))?;
    let q: [f64; 4] = m
        .world_from_camera_rotation_xyzw
        .as_slice()
        .try_into()
        .map_err(|_| corrupt(path, ctx("camera rotation is not 4 values")))?;
    let cam = m
        .camera
        .ok_or_else(|| corrupt(path, ctx("no camera intrinsics")))?;
    let sample = Sample {
        seed: m.seed,
        index: m.index,
        time_ns: m.time_ns,
        status,
        settle_steps: m.settle_steps,
        max_speed: m.max_speed,
        command: m.command,
        positions_si: m.positions_si,
        positions_steps: m.positions_steps,
        image: Vec::new(),
        image_format: m.image_format,
        camera: CameraIntrinsics {
            width_px: cam.width_px,
            height_px: cam.height_px,
            fx_px: cam.fx_px,
            fy_px: cam.fy_px,
            cx_px: cam.cx_px,
            cy_px: cam.cy_px,
        },
        world_from_camera_translation_m: t,
        world_from_camera_rotation_xyzw: q,
        landmarks_px: m
            .landmarks_px
            .chunks_exact(2)
            .map(|p| [p[0], p[1]])
            .collect(),
        landmarks_world_m: m
            .landmarks_world_m
            .chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect(),
        landmarks_visible: m.landmarks_visible,
        skin_vertices_m: None,
        depth_m: None,
        randomisation: m.randomisation,
        safety_events: m.safety_events,
        model_hash: m.model_hash,
    };
    Ok(SampleMeta {
        sample,
        has_image: m.has_image,
        has_depth: m.has_depth,
        has_skin: m.has_skin,
    })
}

fn decode_xyz_cloud(path: &Path, index: u64, data: &[u8]) -> Result<Vec<[f32; 3]>> {
    let pc = fg::PointCloud::decode(data)
        .map_err(|e| corrupt(path, format!("sample {index}: foxglove.PointCloud: {e}")))?;
    if pc.point_stride != 12 || pc.data.len() % 12 != 0 {
        return Err(corrupt(
            path,
            format!(
                "sample {index}: skin point cloud stride {} / {} bytes, expected 12-byte xyz points",
                pc.point_stride,
                pc.data.len()
            ),
        ));
    }
    Ok(pc
        .data
        .chunks_exact(12)
        .map(|p| {
            let f = |o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

/// Groups a shard's messages back into samples (see the module docs for the rules).
pub struct Assembler {
    path: PathBuf,
    meta_only: bool,
    pending: Option<Pending>,
}

struct Pending {
    meta: SampleMeta,
    sequence: u32,
    got_image: bool,
    got_depth: bool,
    got_skin: bool,
}

impl Assembler {
    pub fn new(path: &Path, meta_only: bool) -> Self {
        Assembler {
            path: path.to_path_buf(),
            meta_only,
            pending: None,
        }
    }

    /// Feeds one message; returns a completed sample when `msg` starts the next one.
    pub fn push(
        &mut self,
        topic: &str,
        schema_name: Option<&str>,
        sequence: u32,
        log_time: u64,
        data: &[u8],
    ) -> Result<Option<SampleMeta>> {
        let Some(topic) = Topic::from_name(topic) else {
            return Ok(None); // a channel this version does not know: skipped
        };
        if schema_name != Some(topic.schema_name()) {
            return Err(corrupt(
                &self.path,
                format!(
                    "topic {}: schema expected {}, got {}",
                    topic.name(),
                    topic.schema_name(),
                    schema_name.unwrap_or("none")
                ),
            ));
        }
        if topic == Topic::Sample {
            let meta = decode_sample_message(&self.path, data)?;
            if sequence != sequence_of(meta.sample.index) || log_time != meta.sample.time_ns {
                return Err(corrupt(
                    &self.path,
                    format!(
                        "sample {}: message sequence/log_time expected {}/{}, got {sequence}/{log_time}",
                        meta.sample.index,
                        sequence_of(meta.sample.index),
                        meta.sample.time_ns
                    ),
                ));
            }
            let done = self.finish()?;
            self.pending = Some(Pending {
                meta,
                sequence,
                got_image: false,
                got_depth: false,
                got_skin: false,
            });
            return Ok(done);
        }
        if self.meta_only {
            return Ok(None);
        }
        let path = &self.path;
        let Some(p) = self.pending.as_mut() else {
            return Err(corrupt(
                path,
                format!("{} message before any /facetwin/sample", topic.name()),
            ));
        };
        let index = p.meta.sample.index;
        if sequence != p.sequence || log_time != p.meta.sample.time_ns {
            return Err(corrupt(
                path,
                format!(
                    "{} message with sequence/log_time {sequence}/{log_time} inside sample {index} ({}/{})",
                    topic.name(),
                    p.sequence,
                    p.meta.sample.time_ns
                ),
            ));
        }
        let dup = |got: bool| {
            if got {
                Err(corrupt(
                    path,
                    format!("sample {index}: two {} messages", topic.name()),
                ))
            } else {
                Ok(())
            }
        };
        match topic {
            Topic::Image => {
                dup(p.got_image)?;
                let m = fg::CompressedImage::decode(data).map_err(|e| {
                    corrupt(
                        path,
                        format!("sample {index}: foxglove.CompressedImage: {e}"),
                    )
                })?;
                p.meta.sample.image = m.data;
                p.got_image = true;
            }
            Topic::Depth => {
                dup(p.got_depth)?;
                let m = fg::RawImage::decode(data).map_err(|e| {
                    corrupt(path, format!("sample {index}: foxglove.RawImage: {e}"))
                })?;
                if m.encoding != "32FC1" || m.data.len() % 4 != 0 {
                    return Err(corrupt(
                        path,
                        format!(
                            "sample {index}: depth encoding {} with {} bytes, expected 32FC1",
                            m.encoding,
                            m.data.len()
                        ),
                    ));
                }
                p.meta.sample.depth_m = Some(
                    m.data
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                );
                p.got_depth = true;
            }
            Topic::Skin => {
                dup(p.got_skin)?;
                p.meta.sample.skin_vertices_m = Some(decode_xyz_cloud(path, index, data)?);
                p.got_skin = true;
            }
            // Derived views of data already in /facetwin/sample.
            Topic::Tf
            | Topic::Calibration
            | Topic::Landmarks2d
            | Topic::Landmarks3d
            | Topic::Sample => {}
        }
        Ok(None)
    }

    /// Ends the current sample (at the next `/facetwin/sample` or the end of the shard).
    pub fn finish(&mut self) -> Result<Option<SampleMeta>> {
        let Some(p) = self.pending.take() else {
            return Ok(None);
        };
        if !self.meta_only {
            let index = p.meta.sample.index;
            for (announced, got, topic) in [
                (p.meta.has_image, p.got_image, Topic::Image),
                (p.meta.has_depth, p.got_depth, Topic::Depth),
                (p.meta.has_skin, p.got_skin, Topic::Skin),
            ] {
                if announced != got {
                    return Err(corrupt(
                        &self.path,
                        format!(
                            "sample {index}: {} message expected {announced}, got {got}",
                            topic.name()
                        ),
                    ));
                }
            }
        }
        Ok(Some(p.meta))
    }
}
