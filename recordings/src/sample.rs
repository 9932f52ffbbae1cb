//! One dataset sample: what a single `command → settle → observe` cycle produced.
//!
//! Units are SI at this boundary: metres, radians, seconds; pixels for image coordinates
//! (origin at the top-left pixel corner, x right, y down). Raw motor steps appear only as
//! `positions_steps`, copied from the bus state for sim-to-real comparisons.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Whether a sample can be trusted. Diverged and unsettled samples are recorded, never dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum SampleStatus {
    /// Settled within tolerance; every observation is valid.
    Ok,
    /// The simulation diverged (NaN or MuJoCo warning); observations are absent or meaningless.
    Diverged,
    /// Did not settle within the step budget; observations are of the last (moving) state.
    NotSettled,
    /// The safety layer acted during the sample (watchdog, stall, bus fault, emergency stop):
    /// the face may not show the command; `safety_events` says what happened.
    Safety,
}

impl SampleStatus {
    pub const ALL: [SampleStatus; 4] = [
        SampleStatus::Ok,
        SampleStatus::Diverged,
        SampleStatus::NotSettled,
        SampleStatus::Safety,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            SampleStatus::Ok => "ok",
            SampleStatus::Diverged => "diverged",
            SampleStatus::NotSettled => "not_settled",
            SampleStatus::Safety => "safety",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.as_str() == s)
    }
}

/// Pinhole intrinsics of the camera that took the image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

/// One sample of a dataset. Everything needed to train on it or to inspect it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The dataset seed and this sample's global index: sample `index` depends only on
    /// `(seed, index, config)`.
    pub seed: u64,
    pub index: u64,
    /// Log time of the sample in nanoseconds: simulation time, never wall time (set by the
    /// generator; monotone in `index`).
    pub time_ns: u64,
    pub status: SampleStatus,
    /// Simulation steps the settle took, and the largest DOF speed at its end.
    pub settle_steps: u32,
    pub max_speed: f64,
    /// Normalised command sent, one per actuator in table order (32).
    pub command: Vec<f64>,
    /// Actuator positions reached, SI (m or rad) and in motor steps, table order (32 each).
    pub positions_si: Vec<f64>,
    pub positions_steps: Vec<i32>,
    /// Encoded image bytes (`image_format` is "png" or "jpeg"); empty for a diverged sample.
    pub image: Vec<u8>,
    pub image_format: String,
    pub camera: CameraIntrinsics,
    /// Pose of the camera in the world (skull) frame: translation (m) and rotation quaternion
    /// (x, y, z, w). Camera axes follow the OpenCV/Foxglove convention: x right, y down, z forward.
    pub world_from_camera_translation_m: [f64; 3],
    pub world_from_camera_rotation_xyzw: [f64; 4],
    /// 68 iBUG landmarks + 2 pupils: image pixels, world metres, visibility.
    pub landmarks_px: Vec<[f64; 2]>,
    pub landmarks_world_m: Vec<[f64; 3]>,
    pub landmarks_visible: Vec<bool>,
    /// Optional: render-skin vertices in world metres (topology is the model's, fixed per
    /// dataset) and a depth image in metres (row-major, `camera.width_px × camera.height_px`).
    pub skin_vertices_m: Option<Vec<[f32; 3]>>,
    pub depth_m: Option<Vec<f32>>,
    /// Domain-randomisation parameters used for this sample, by name (empty when off).
    pub randomisation: BTreeMap<String, f64>,
    /// SHA-256 (hex) of the MJCF model instance that produced the sample.
    pub model_hash: String,
    /// What the safety layer did during the sample, one line per event (empty unless the status
    /// is `safety`).
    #[serde(default)]
    pub safety_events: Vec<String>,
}

impl SampleStatus {
    /// One-byte code used in exports: 0 ok, 1 diverged, 2 not settled, 3 safety.
    pub fn code(self) -> u8 {
        match self {
            SampleStatus::Ok => 0,
            SampleStatus::Diverged => 1,
            SampleStatus::NotSettled => 2,
            SampleStatus::Safety => 3,
        }
    }
}

impl Sample {
    /// Checks the shapes the recording format relies on: 32 commands and positions (actuator
    /// table order), 70 landmarks in 2D, 3D and visibility, a known image format, a depth image
    /// of `width_px × height_px`, a non-empty model hash.
    pub fn validate(&self) -> crate::error::Result<()> {
        use facetwin_mjcf::actuators::ACTUATOR_COUNT;
        use facetwin_mjcf::landmarks::LANDMARK_COUNT;
        let bad = |what: &'static str, expected: String, got: String| {
            Err(crate::error::RecordingsError::BadSample {
                index: self.index,
                what,
                expected,
                got,
            })
        };
        for (what, n) in [
            ("command length", self.command.len()),
            ("positions_si length", self.positions_si.len()),
            ("positions_steps length", self.positions_steps.len()),
        ] {
            if n != ACTUATOR_COUNT {
                return bad(what, ACTUATOR_COUNT.to_string(), n.to_string());
            }
        }
        for (what, n) in [
            ("landmarks_px length", self.landmarks_px.len()),
            ("landmarks_world_m length", self.landmarks_world_m.len()),
            ("landmarks_visible length", self.landmarks_visible.len()),
        ] {
            if n != LANDMARK_COUNT {
                return bad(what, LANDMARK_COUNT.to_string(), n.to_string());
            }
        }
        if !self.image.is_empty() && !matches!(self.image_format.as_str(), "png" | "jpeg") {
            return bad(
                "image_format",
                "\"png\" or \"jpeg\"".into(),
                format!("{:?}", self.image_format),
            );
        }
        if let Some(depth) = &self.depth_m {
            let n = self.camera.width_px as usize * self.camera.height_px as usize;
            if depth.len() != n {
                return bad(
                    "depth_m length (width_px × height_px)",
                    n.to_string(),
                    depth.len().to_string(),
                );
            }
        }
        if self.model_hash.is_empty() {
            return bad("model_hash", "SHA-256 hex".into(), "empty".into());
        }
        Ok(())
    }
}
