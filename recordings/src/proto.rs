//! Protobuf messages of a shard and the schemas that go into the MCAP file with them.
//!
//! **Choice of implementation:** `prost` derive structs written here, no build script, no
//! `protoc`, no `protox`. It is the lightest option (prost + prost-types are all it takes; the
//! `foxglove` crate would add tracing, parking_lot, arc-swap, … even with default features off,
//! and protox a parser with its own dependency tree).
//!
//! * **Foxglove messages** ([`foxglove`]): the structs mirror the official
//!   `foxglove/*.proto` (field names and numbers as in foxglove-sdk `schemas/proto/foxglove`),
//!   restricted to the fields this crate writes; protobuf readers skip absent fields, so a
//!   subset is wire compatible. Their schemas are the official compiled descriptors, vendored
//!   verbatim as `recordings/schemas/foxglove/<Name>.bin` from the `foxglove` crate 0.30.3 on
//!   crates.io (MIT): each is a serialised `google.protobuf.FileDescriptorSet` holding the
//!   message's file and all its dependencies (`google/protobuf/timestamp.proto`, …), which is
//!   exactly what an MCAP `protobuf` schema record must contain. A test walks the wire encoding
//!   of every message written against these descriptors (field numbers and wire types).
//! * **Project message** `facetwin.Sample` ([`facetwin`]): its descriptor is built in code with
//!   `prost-types` ([`facetwin::file_descriptor_set`]), from one table next to the struct. The
//!   equivalent `.proto` text is in that module's docs.

/// A schema as it is written into an MCAP schema record (`encoding = "protobuf"`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProtoSchema {
    /// Fully qualified message name, e.g. `foxglove.CompressedImage`.
    pub name: &'static str,
    /// Serialised `google.protobuf.FileDescriptorSet`.
    pub data: Vec<u8>,
}

/// Foxglove messages (subset of fields; names and numbers as in the official `.proto` files).
pub mod foxglove {
    /// `google.protobuf.Timestamp`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Timestamp {
        #[prost(int64, tag = "1")]
        pub seconds: i64,
        #[prost(int32, tag = "2")]
        pub nanos: i32,
    }

    impl Timestamp {
        pub fn from_ns(time_ns: u64) -> Self {
            // u64 ns / 1e9 fits an i64 second count; the remainder fits i32.
            Timestamp {
                seconds: (time_ns / 1_000_000_000) as i64,
                nanos: (time_ns % 1_000_000_000) as i32,
            }
        }
    }

    /// `foxglove.CompressedImage`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct CompressedImage {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        #[prost(string, tag = "4")]
        pub frame_id: String,
        #[prost(bytes = "vec", tag = "2")]
        pub data: Vec<u8>,
        #[prost(string, tag = "3")]
        pub format: String,
    }

    /// `foxglove.RawImage`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct RawImage {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        #[prost(string, tag = "7")]
        pub frame_id: String,
        #[prost(fixed32, tag = "2")]
        pub width: u32,
        #[prost(fixed32, tag = "3")]
        pub height: u32,
        #[prost(string, tag = "4")]
        pub encoding: String,
        #[prost(fixed32, tag = "5")]
        pub step: u32,
        #[prost(bytes = "vec", tag = "6")]
        pub data: Vec<u8>,
    }

    /// `foxglove.CameraCalibration`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct CameraCalibration {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        #[prost(string, tag = "9")]
        pub frame_id: String,
        #[prost(fixed32, tag = "2")]
        pub width: u32,
        #[prost(fixed32, tag = "3")]
        pub height: u32,
        #[prost(string, tag = "4")]
        pub distortion_model: String,
        #[prost(double, repeated, tag = "5")]
        pub d: Vec<f64>,
        #[prost(double, repeated, tag = "6")]
        pub k: Vec<f64>,
        #[prost(double, repeated, tag = "7")]
        pub r: Vec<f64>,
        #[prost(double, repeated, tag = "8")]
        pub p: Vec<f64>,
    }

    /// `foxglove.Vector3`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Vector3 {
        #[prost(double, tag = "1")]
        pub x: f64,
        #[prost(double, tag = "2")]
        pub y: f64,
        #[prost(double, tag = "3")]
        pub z: f64,
    }

    /// `foxglove.Quaternion`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Quaternion {
        #[prost(double, tag = "1")]
        pub x: f64,
        #[prost(double, tag = "2")]
        pub y: f64,
        #[prost(double, tag = "3")]
        pub z: f64,
        #[prost(double, tag = "4")]
        pub w: f64,
    }

    /// `foxglove.Pose`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Pose {
        #[prost(message, optional, tag = "1")]
        pub position: Option<Vector3>,
        #[prost(message, optional, tag = "2")]
        pub orientation: Option<Quaternion>,
    }

    /// `foxglove.FrameTransform`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct FrameTransform {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        #[prost(string, tag = "2")]
        pub parent_frame_id: String,
        #[prost(string, tag = "3")]
        pub child_frame_id: String,
        #[prost(message, optional, tag = "4")]
        pub translation: Option<Vector3>,
        #[prost(message, optional, tag = "5")]
        pub rotation: Option<Quaternion>,
    }

    /// `foxglove.PackedElementField`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct PackedElementField {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(fixed32, tag = "2")]
        pub offset: u32,
        /// `foxglove.PackedElementField.NumericType`.
        #[prost(int32, tag = "3")]
        pub r#type: i32,
    }

    /// `foxglove.PackedElementField.NumericType.FLOAT32`.
    pub const NUMERIC_TYPE_FLOAT32: i32 = 7;

    /// `foxglove.PointCloud`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct PointCloud {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        #[prost(string, tag = "2")]
        pub frame_id: String,
        #[prost(message, optional, tag = "3")]
        pub pose: Option<Pose>,
        #[prost(fixed32, tag = "4")]
        pub point_stride: u32,
        #[prost(message, repeated, tag = "5")]
        pub fields: Vec<PackedElementField>,
        #[prost(bytes = "vec", tag = "6")]
        pub data: Vec<u8>,
    }

    /// `foxglove.Point2`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Point2 {
        #[prost(double, tag = "1")]
        pub x: f64,
        #[prost(double, tag = "2")]
        pub y: f64,
    }

    /// `foxglove.Color` (components 0..1).
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct Color {
        #[prost(double, tag = "1")]
        pub r: f64,
        #[prost(double, tag = "2")]
        pub g: f64,
        #[prost(double, tag = "3")]
        pub b: f64,
        #[prost(double, tag = "4")]
        pub a: f64,
    }

    /// `foxglove.PointsAnnotation`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct PointsAnnotation {
        #[prost(message, optional, tag = "1")]
        pub timestamp: Option<Timestamp>,
        /// `foxglove.PointsAnnotation.Type`.
        #[prost(int32, tag = "2")]
        pub r#type: i32,
        #[prost(message, repeated, tag = "3")]
        pub points: Vec<Point2>,
        #[prost(message, optional, tag = "4")]
        pub outline_color: Option<Color>,
        #[prost(message, repeated, tag = "5")]
        pub outline_colors: Vec<Color>,
        #[prost(message, optional, tag = "6")]
        pub fill_color: Option<Color>,
        #[prost(double, tag = "7")]
        pub thickness: f64,
    }

    /// `foxglove.PointsAnnotation.Type.POINTS`.
    pub const POINTS_ANNOTATION_TYPE_POINTS: i32 = 1;

    /// `foxglove.ImageAnnotations` (points only).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ImageAnnotations {
        #[prost(message, repeated, tag = "2")]
        pub points: Vec<PointsAnnotation>,
    }

    /// The official descriptor sets, vendored from the `foxglove` crate (see the module docs).
    pub mod descriptors {
        pub const COMPRESSED_IMAGE: &[u8] =
            include_bytes!("../schemas/foxglove/CompressedImage.bin");
        pub const RAW_IMAGE: &[u8] = include_bytes!("../schemas/foxglove/RawImage.bin");
        pub const CAMERA_CALIBRATION: &[u8] =
            include_bytes!("../schemas/foxglove/CameraCalibration.bin");
        pub const FRAME_TRANSFORM: &[u8] = include_bytes!("../schemas/foxglove/FrameTransform.bin");
        pub const POINT_CLOUD: &[u8] = include_bytes!("../schemas/foxglove/PointCloud.bin");
        pub const IMAGE_ANNOTATIONS: &[u8] =
            include_bytes!("../schemas/foxglove/ImageAnnotations.bin");
    }
}

/// The project message `facetwin.Sample`: everything of a sample but the image, depth and skin.
///
/// Equivalent `.proto` (the descriptor is built from [`SAMPLE_FIELDS`], not parsed from this):
///
/// ```proto
/// syntax = "proto3";
/// package facetwin;
///
/// message CameraIntrinsics {
///   uint32 width_px = 1;  uint32 height_px = 2;
///   double fx_px = 3;  double fy_px = 4;  double cx_px = 5;  double cy_px = 6;
/// }
///
/// message Sample {
///   enum Status { STATUS_UNSPECIFIED = 0; STATUS_OK = 1; STATUS_DIVERGED = 2; STATUS_NOT_SETTLED = 3; STATUS_SAFETY = 4; }
///   uint64 seed = 1;
///   uint64 index = 2;
///   uint64 time_ns = 3;                  // = MCAP log_time of all the sample's messages
///   Status status = 4;
///   uint32 settle_steps = 5;
///   double max_speed = 6;                // largest DOF speed at the end of the settle (SI)
///   repeated double command = 7;         // 32, normalised, actuator table order
///   repeated double positions_si = 8;    // 32, m or rad
///   repeated sint32 positions_steps = 9; // 32, motor steps
///   repeated double landmarks_px = 10;   // 70 × (x, y), pixels
///   repeated double landmarks_world_m = 11; // 70 × (x, y, z), metres, world frame
///   repeated bool landmarks_visible = 12;   // 70
///   map<string, double> randomisation = 13;
///   string model_hash = 14;              // SHA-256 hex of the MJCF instance
///   string image_format = 15;            // "png" or "jpeg"
///   CameraIntrinsics camera = 16;
///   repeated double world_from_camera_translation_m = 17; // 3
///   repeated double world_from_camera_rotation_xyzw = 18; // 4
///   bool has_image = 19;                 // a /camera/image message follows
///   bool has_depth = 20;                 // a /camera/depth message follows
///   bool has_skin = 21;                  // a /face/skin message follows
///   repeated string safety_events = 22;  // what the safety layer did (status SAFETY)
/// }
/// ```
///
/// [`SAMPLE_FIELDS`]: facetwin::SAMPLE_FIELDS
pub mod facetwin {
    use std::collections::BTreeMap;

    use prost::Message as _;
    use prost_types::field_descriptor_proto::{Label, Type};
    use prost_types::{
        DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
        FileDescriptorProto, FileDescriptorSet, MessageOptions,
    };

    pub const STATUS_UNSPECIFIED: i32 = 0;
    pub const STATUS_OK: i32 = 1;
    pub const STATUS_DIVERGED: i32 = 2;
    pub const STATUS_NOT_SETTLED: i32 = 3;
    pub const STATUS_SAFETY: i32 = 4;

    /// `facetwin.CameraIntrinsics`.
    #[derive(Clone, Copy, PartialEq, prost::Message)]
    pub struct CameraIntrinsics {
        #[prost(uint32, tag = "1")]
        pub width_px: u32,
        #[prost(uint32, tag = "2")]
        pub height_px: u32,
        #[prost(double, tag = "3")]
        pub fx_px: f64,
        #[prost(double, tag = "4")]
        pub fy_px: f64,
        #[prost(double, tag = "5")]
        pub cx_px: f64,
        #[prost(double, tag = "6")]
        pub cy_px: f64,
    }

    /// `facetwin.Sample` (see the module docs for the `.proto`).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Sample {
        #[prost(uint64, tag = "1")]
        pub seed: u64,
        #[prost(uint64, tag = "2")]
        pub index: u64,
        #[prost(uint64, tag = "3")]
        pub time_ns: u64,
        #[prost(int32, tag = "4")]
        pub status: i32,
        #[prost(uint32, tag = "5")]
        pub settle_steps: u32,
        #[prost(double, tag = "6")]
        pub max_speed: f64,
        #[prost(double, repeated, tag = "7")]
        pub command: Vec<f64>,
        #[prost(double, repeated, tag = "8")]
        pub positions_si: Vec<f64>,
        #[prost(sint32, repeated, tag = "9")]
        pub positions_steps: Vec<i32>,
        #[prost(double, repeated, tag = "10")]
        pub landmarks_px: Vec<f64>,
        #[prost(double, repeated, tag = "11")]
        pub landmarks_world_m: Vec<f64>,
        #[prost(bool, repeated, tag = "12")]
        pub landmarks_visible: Vec<bool>,
        #[prost(btree_map = "string, double", tag = "13")]
        pub randomisation: BTreeMap<String, f64>,
        #[prost(string, tag = "14")]
        pub model_hash: String,
        #[prost(string, tag = "15")]
        pub image_format: String,
        #[prost(message, optional, tag = "16")]
        pub camera: Option<CameraIntrinsics>,
        #[prost(double, repeated, tag = "17")]
        pub world_from_camera_translation_m: Vec<f64>,
        #[prost(double, repeated, tag = "18")]
        pub world_from_camera_rotation_xyzw: Vec<f64>,
        #[prost(bool, tag = "19")]
        pub has_image: bool,
        #[prost(bool, tag = "20")]
        pub has_depth: bool,
        #[prost(bool, tag = "21")]
        pub has_skin: bool,
        #[prost(string, repeated, tag = "22")]
        pub safety_events: Vec<String>,
    }

    /// How a field appears in the descriptor: name, number, repeated?, type, type name.
    pub type FieldSpec = (&'static str, i32, bool, Type, &'static str);

    /// `facetwin.Sample`'s fields, the one source of its descriptor (must agree with the
    /// struct's `#[prost]` attributes; a test checks the encoding against the descriptor).
    pub const SAMPLE_FIELDS: &[FieldSpec] = &[
        ("seed", 1, false, Type::Uint64, ""),
        ("index", 2, false, Type::Uint64, ""),
        ("time_ns", 3, false, Type::Uint64, ""),
        ("status", 4, false, Type::Enum, ".facetwin.Sample.Status"),
        ("settle_steps", 5, false, Type::Uint32, ""),
        ("max_speed", 6, false, Type::Double, ""),
        ("command", 7, true, Type::Double, ""),
        ("positions_si", 8, true, Type::Double, ""),
        ("positions_steps", 9, true, Type::Sint32, ""),
        ("landmarks_px", 10, true, Type::Double, ""),
        ("landmarks_world_m", 11, true, Type::Double, ""),
        ("landmarks_visible", 12, true, Type::Bool, ""),
        (
            "randomisation",
            13,
            true,
            Type::Message,
            ".facetwin.Sample.RandomisationEntry",
        ),
        ("model_hash", 14, false, Type::String, ""),
        ("image_format", 15, false, Type::String, ""),
        (
            "camera",
            16,
            false,
            Type::Message,
            ".facetwin.CameraIntrinsics",
        ),
        (
            "world_from_camera_translation_m",
            17,
            true,
            Type::Double,
            "",
        ),
        (
            "world_from_camera_rotation_xyzw",
            18,
            true,
            Type::Double,
            "",
        ),
        ("has_image", 19, false, Type::Bool, ""),
        ("has_depth", 20, false, Type::Bool, ""),
        ("has_skin", 21, false, Type::Bool, ""),
        ("safety_events", 22, true, Type::String, ""),
    ];

    const CAMERA_FIELDS: &[FieldSpec] = &[
        ("width_px", 1, false, Type::Uint32, ""),
        ("height_px", 2, false, Type::Uint32, ""),
        ("fx_px", 3, false, Type::Double, ""),
        ("fy_px", 4, false, Type::Double, ""),
        ("cx_px", 5, false, Type::Double, ""),
        ("cy_px", 6, false, Type::Double, ""),
    ];

    const RANDOMISATION_ENTRY_FIELDS: &[FieldSpec] = &[
        ("key", 1, false, Type::String, ""),
        ("value", 2, false, Type::Double, ""),
    ];

    /// protoc's json_name: lowerCamelCase of the field name.
    fn json_name(name: &str) -> String {
        let mut out = String::with_capacity(name.len());
        let mut upper = false;
        for c in name.chars() {
            if c == '_' {
                upper = true;
            } else if upper {
                out.extend(c.to_uppercase());
                upper = false;
            } else {
                out.push(c);
            }
        }
        out
    }

    fn fields(specs: &[FieldSpec]) -> Vec<FieldDescriptorProto> {
        specs
            .iter()
            .map(
                |&(name, number, repeated, ty, type_name)| FieldDescriptorProto {
                    name: Some(name.to_string()),
                    number: Some(number),
                    label: Some(if repeated {
                        Label::Repeated
                    } else {
                        Label::Optional
                    } as i32),
                    r#type: Some(ty as i32),
                    type_name: (!type_name.is_empty()).then(|| type_name.to_string()),
                    json_name: Some(json_name(name)),
                    ..Default::default()
                },
            )
            .collect()
    }

    /// `facetwin/Sample.proto` as a `FileDescriptorProto`.
    pub fn file_descriptor() -> FileDescriptorProto {
        let status = EnumDescriptorProto {
            name: Some("Status".into()),
            value: [
                "STATUS_UNSPECIFIED",
                "STATUS_OK",
                "STATUS_DIVERGED",
                "STATUS_NOT_SETTLED",
                "STATUS_SAFETY",
            ]
            .iter()
            .zip(0..)
            .map(|(name, number)| EnumValueDescriptorProto {
                name: Some(name.to_string()),
                number: Some(number),
                ..Default::default()
            })
            .collect(),
            ..Default::default()
        };
        let randomisation_entry = DescriptorProto {
            name: Some("RandomisationEntry".into()),
            field: fields(RANDOMISATION_ENTRY_FIELDS),
            options: Some(MessageOptions {
                map_entry: Some(true),
                ..Default::default()
            }),
            ..Default::default()
        };
        let sample = DescriptorProto {
            name: Some("Sample".into()),
            field: fields(SAMPLE_FIELDS),
            nested_type: vec![randomisation_entry],
            enum_type: vec![status],
            ..Default::default()
        };
        let camera = DescriptorProto {
            name: Some("CameraIntrinsics".into()),
            field: fields(CAMERA_FIELDS),
            ..Default::default()
        };
        FileDescriptorProto {
            name: Some("facetwin/Sample.proto".into()),
            package: Some("facetwin".into()),
            message_type: vec![camera, sample],
            syntax: Some("proto3".into()),
            ..Default::default()
        }
    }

    /// The serialised `FileDescriptorSet` of `facetwin.Sample` (no dependencies).
    pub fn file_descriptor_set() -> Vec<u8> {
        FileDescriptorSet {
            file: vec![file_descriptor()],
        }
        .encode_to_vec()
    }
}

/// Encodes any prost message (shorthand used by the codec).
pub(crate) fn encode<M: prost::Message>(m: &M) -> Vec<u8> {
    m.encode_to_vec()
}
