//! The robot description: every parameter the MJCF is generated from, read from TOML.
//!
//! `mjcf/pengrui.toml` is the checked-in description of the default face and is embedded in the
//! binary ([`Description::embedded`]). Anchors are given for the robot's left side and the
//! midline; each `_l` anchor is mirrored (`y → -y`) to make its `_r` partner unless the
//! description gives that `_r` anchor itself. A real robot is never exactly symmetric: an explicit
//! `_r` anchor (its own pad point and pull direction) is how a description says so, and
//! `--randomise anchors` draws both sides independently.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::actuators::{ACTUATORS, FACIAL_COUNT, actuator_by_name};
use crate::error::MjcfError;

/// The embedded default description (the text of `mjcf/pengrui.toml`).
pub const EMBEDDED_TOML: &str = include_str!("../pengrui.toml");

/// Shape of the skin surface (metres, head frame: x forward, y left, z up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaceShape {
    /// Half the face width at the cheekbones (zygion), the widest point of the outline.
    pub half_width_m: f64,
    /// Top of the mask (the hairline, trichion).
    pub top_m: f64,
    /// Bottom of the chin (gnathion).
    pub chin_m: f64,
    /// Height (z) of the widest point of the outline (zygion).
    pub zygion_v_m: f64,
    /// Half width of the forehead at the top of the mask.
    pub forehead_half_width_m: f64,
    /// Half width of the jaw at its angle (gonion) and the height of that angle.
    pub jaw_half_width_m: f64,
    pub jaw_angle_v_m: f64,
    /// Half width of the flat of the chin, where the jaw line meets the chin's round.
    pub chin_half_width_m: f64,
    /// Depth of the face at its centre.
    pub front_m: f64,
    /// Centre `(|y|, z)` of the left/right eyeball (the pupil at rest).
    pub eye_centre_m: [f64; 2],
    /// Half length and half height of the palpebral fissure (the eye opening in the skin).
    pub eye_half_axes_m: [f64; 2],
    /// How far the fissure's centre lies below the pupil (the upper lid covers more of the iris).
    pub eye_fissure_drop_m: f64,
    pub eye_socket_m: f64,
    pub brow_ridge_m: f64,
    pub nose_height_m: f64,
    pub nose_tip_v_m: f64,
    pub cheek_m: f64,
    pub lip_m: f64,
    pub chin_m_height: f64,
    /// Height (z) of the mouth slit.
    pub mouth_v_m: f64,
    /// Half width of the mouth slit (corner to midline).
    pub mouth_half_width_m: f64,
    /// Gap between the lips at rest.
    pub mouth_gap_m: f64,
    /// Grid spacing of the physics mesh (sets the number of skin DOFs).
    pub physics_spacing_m: f64,
    /// Render mesh = physics grid subdivided this many times per cell edge.
    pub render_subdivision: u32,
    /// Whether the render skin follows the physics vertices smoothly (a cubic interpolation of
    /// their displacements, see `smooth_binding`) instead of linearly per physics triangle. Only
    /// the drawing between physics vertices changes.
    #[serde(default)]
    pub smooth_render: bool,
}

/// The silicone skin material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Silicone {
    pub young_pa: f64,
    pub poisson: f64,
    pub thickness_m: f64,
    pub density_kg_m3: f64,
    /// Edge damping of the flex (N s/m).
    pub damping: f64,
    /// Whether the skin resists bending as well as stretching (MuJoCo `elastic2d="both"`): a
    /// silicone sheet of `thickness_m` has bending stiffness `E t³ / 12(1-ν²)`, which spreads a pad's
    /// pull over a length `(D/k)^¼` of the skin on its foundation and keeps a compressed region from
    /// folding two ways. `false` is a stretch-only membrane.
    #[serde(default)]
    pub bending: bool,
}

/// The soft tissue between the skin and the skull: an elastic foundation.
///
/// A bare membrane tied to the skull at its border is not well posed: compressed, it buckles into
/// folds, and the fold it ends in depends on the pose before. A real face skin rests on soft
/// tissue (and an animatronic skin on foam or on the skull shell), which pushes back wherever the
/// skin leaves its rest place. The twin models that layer as a linear spring from every free skin
/// vertex to its rest position on the skull: `k = young_pa / thickness_m × (vertex area)`, the
/// stiffness of a column of the layer under one vertex (Winkler foundation). It is isotropic, so
/// it also resists the skin sliding over the layer, which a real skin does more freely.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoftTissue {
    /// Young's modulus of the layer (Pa): open-cell foam and subcutaneous tissue are 10-50 kPa.
    pub young_pa: f64,
    /// Thickness of the layer (m).
    pub thickness_m: f64,
}

/// Simulation settings baked into the MJCF.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSettings {
    pub timestep_secs: f64,
    /// Position gain of a linear linkage (N/m): the stiffness of a held stepper through its linkage.
    pub linear_kp: f64,
    /// Position gain of the eye and lid joints (N m/rad).
    pub rotary_kp: f64,
    /// Position gain of the neck joints (N m/rad).
    pub neck_kp: f64,
    /// Position gain of the jaw hinge (N m/rad); it holds the lower face against the skin.
    pub jaw_kp: f64,
    /// Armature (kg) added to each of the skin's translational DOFs. The skin keeps its true mass
    /// (that is what gravity pulls on); the armature is inertia only, and it conditions the
    /// discrete integrator's effective-metric solve as a heavier skin would. It shapes the path
    /// to equilibrium, never the equilibrium itself.
    pub skin_armature_kg: f64,
    /// Stiffness (N/m) of a facial linkage's pad across its pull axis. A linkage is a pushrod with
    /// ball joints: it holds its pad along the pull axis (the stepper, `linear_kp`) and only
    /// loosely across it.
    pub linkage_lateral_n_per_m: f64,
    /// Stiffness (N/m) of the compliant coupler between a facial linkage and its pad, along the
    /// pull axis. The stepper holds its rod where it is commanded (`linear_kp`); the coupler in series
    /// lets the pad give a little under the skin's load, so an idle pad yields to its neighbours
    /// instead of locking their skin. Absent: the pad sits rigidly on the rod.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupler_n_per_m: Option<f64>,
}

/// The camera that watches the face.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Camera position in the world frame (the head centre is the origin at the neutral pose).
    pub pos_m: [f64; 3],
    /// Point the camera looks at.
    pub target_m: [f64; 3],
    pub fovy_deg: f64,
    pub width_px: u32,
    pub height_px: u32,
}

/// What a linkage is mounted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mount {
    Skull,
    Jaw,
}

/// Which lip an anchor on the mouth slit belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Lip {
    #[default]
    None,
    Upper,
    Lower,
}

/// Where a facial linkage grips the skin and which way it pulls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Anchor {
    pub actuator: String,
    /// Parameter point `(y, z)` of the anchor pad on the skin.
    pub uv_m: [f64; 2],
    /// Pull direction in the head frame (normalised by the generator).
    pub pull: [f64; 3],
    pub mount: Mount,
    #[serde(default)]
    pub lip: Lip,
    /// Radius (m) of this anchor's pad, if it differs from `mechanics.pad_radius_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pad_radius_m: Option<f64>,
}

/// Eyes, jaw and neck geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mechanics {
    pub eyeball_radius_m: f64,
    /// Depth of the eyeball centre below the skin at the eye centre.
    pub eyeball_inset_m: f64,
    /// Jaw hinge position `(x, z)` in the head frame (axis along y).
    pub jaw_hinge_m: [f64; 2],
    /// Skin points `(y, z)` keyed to the jaw (they ride with it).
    pub jaw_keys_uv_m: Vec<[f64; 2]>,
    /// Skin points `(y, z)` keyed to the skull besides the border (nose bridge).
    pub skull_keys_uv_m: Vec<[f64; 2]>,
    /// Neck base position in the world frame.
    pub neck_base_m: [f64; 3],
    /// Radius (m) of an anchor pad, measured along the skin: every free skin vertex within it is
    /// held by the pad (a pad moulded into the silicone is a patch, not a point). 0 grips one vertex.
    #[serde(default)]
    pub pad_radius_m: f64,
}

/// The whole robot description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Description {
    pub robot_id: String,
    pub face: FaceShape,
    pub silicone: Silicone,
    pub tissue: SoftTissue,
    pub sim: SimSettings,
    pub camera: CameraSpec,
    pub mechanics: Mechanics,
    /// Anchors of the facial linkages: left side and midline, and any `_r` anchor that differs
    /// from the mirror image of its `_l` partner.
    #[serde(rename = "anchor")]
    pub anchors: Vec<Anchor>,
}

impl Default for Description {
    fn default() -> Self {
        // The embedded file is parsed and validated by a unit test, so this cannot fail in a
        // released build; fall back to a panic message that names the file if it ever does.
        match Self::from_toml_str(EMBEDDED_TOML, Path::new("mjcf/pengrui.toml")) {
            Ok(d) => d,
            Err(e) => panic!("embedded description is invalid: {e}"),
        }
    }
}

impl Description {
    /// The embedded default face.
    pub fn embedded() -> Self {
        Self::default()
    }

    /// Reads and validates a description file.
    pub fn from_file(path: &Path) -> Result<Self, MjcfError> {
        let text = std::fs::read_to_string(path).map_err(|source| MjcfError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates TOML text; `path` is only used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, MjcfError> {
        let d: Description = toml::from_str(text).map_err(|e| MjcfError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        d.validate()?;
        Ok(d)
    }

    /// Serialises to TOML.
    pub fn to_toml(&self) -> Result<String, MjcfError> {
        toml::to_string_pretty(self).map_err(|e| MjcfError::Invalid {
            field: "description".into(),
            message: e.to_string(),
        })
    }

    /// A key for this description's generated model that changes whenever the description or the
    /// generator does (SHA-256 of the generator's source fingerprint, written by `build.rs`, and
    /// of [`Description::to_toml`], which round-trips every number exactly). A model cache can
    /// look a model up by it without generating the model first.
    pub fn generation_key(&self) -> Result<String, MjcfError> {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        h.update(env!("FACETWIN_MJCF_GENERATOR_FINGERPRINT").as_bytes());
        h.update([0]);
        h.update(self.to_toml()?.as_bytes());
        Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }

    /// Checks ranges and that every facial actuator has exactly one anchor.
    pub fn validate(&self) -> Result<(), MjcfError> {
        let positive = |field: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(MjcfError::Invalid {
                    field: field.into(),
                    message: format!("must be a positive number, got {x}"),
                })
            }
        };
        positive("silicone.young_pa", self.silicone.young_pa)?;
        positive("silicone.thickness_m", self.silicone.thickness_m)?;
        positive("silicone.density_kg_m3", self.silicone.density_kg_m3)?;
        positive("sim.timestep_secs", self.sim.timestep_secs)?;
        positive("tissue.young_pa", self.tissue.young_pa)?;
        positive("tissue.thickness_m", self.tissue.thickness_m)?;
        positive("sim.skin_armature_kg", self.sim.skin_armature_kg)?;
        positive(
            "sim.linkage_lateral_n_per_m",
            self.sim.linkage_lateral_n_per_m,
        )?;
        if let Some(k) = self.sim.coupler_n_per_m {
            positive("sim.coupler_n_per_m", k)?;
        }
        if !(self.mechanics.pad_radius_m.is_finite() && self.mechanics.pad_radius_m >= 0.0) {
            return Err(MjcfError::Invalid {
                field: "mechanics.pad_radius_m".into(),
                message: format!(
                    "expected a radius >= 0 m, got {}",
                    self.mechanics.pad_radius_m
                ),
            });
        }
        positive("face.physics_spacing_m", self.face.physics_spacing_m)?;
        positive("face.half_width_m", self.face.half_width_m)?;
        positive(
            "face.forehead_half_width_m",
            self.face.forehead_half_width_m,
        )?;
        positive("face.jaw_half_width_m", self.face.jaw_half_width_m)?;
        positive("face.chin_half_width_m", self.face.chin_half_width_m)?;
        let f = &self.face;
        if !(f.chin_m < f.jaw_angle_v_m && f.jaw_angle_v_m < f.zygion_v_m && f.zygion_v_m < f.top_m)
        {
            return Err(MjcfError::Invalid {
                field: "face.jaw_angle_v_m".into(),
                message: "need chin_m < jaw_angle_v_m < zygion_v_m < top_m".into(),
            });
        }
        positive("camera.fovy_deg", self.camera.fovy_deg)?;
        if !(0.0..0.5).contains(&self.silicone.poisson) {
            return Err(MjcfError::Invalid {
                field: "silicone.poisson".into(),
                message: format!("must be in [0, 0.5), got {}", self.silicone.poisson),
            });
        }
        if self.face.top_m <= self.face.chin_m {
            return Err(MjcfError::Invalid {
                field: "face.top_m".into(),
                message: "must be above face.chin_m".into(),
            });
        }
        if self.face.render_subdivision == 0 || self.face.render_subdivision > 8 {
            return Err(MjcfError::Invalid {
                field: "face.render_subdivision".into(),
                message: format!("must be 1..=8, got {}", self.face.render_subdivision),
            });
        }
        if self.camera.width_px == 0 || self.camera.height_px == 0 {
            return Err(MjcfError::Invalid {
                field: "camera".into(),
                message: "image size must be non-zero".into(),
            });
        }
        let mut seen = [false; FACIAL_COUNT];
        for a in &self.anchors {
            let spec = actuator_by_name(&a.actuator).ok_or_else(|| MjcfError::UnknownActuator {
                name: a.actuator.clone(),
            })?;
            if !spec.is_facial() || spec.name == "jaw_open" {
                return Err(MjcfError::Invalid {
                    field: format!("anchor {}", a.actuator),
                    message: "anchors are given for facial linkages (jaw_open is a hinge)".into(),
                });
            }
            if let Some(stem) = a.actuator.strip_suffix("_r") {
                let left = format!("{stem}_l");
                if !self.anchors.iter().any(|l| l.actuator == left) {
                    return Err(MjcfError::Invalid {
                        field: format!("anchor {}", a.actuator),
                        message: format!(
                            "an _r anchor overrides the mirror image of its _l partner: give `{left}` too"
                        ),
                    });
                }
                if a.uv_m[0] > 0.0 {
                    return Err(MjcfError::Invalid {
                        field: format!("anchor {}", a.actuator),
                        message: format!(
                            "a right-side pad lies at y <= 0 (head frame, y = robot's left), got y = {} m",
                            a.uv_m[0]
                        ),
                    });
                }
            }
            if seen[spec.index] {
                return Err(MjcfError::Invalid {
                    field: format!("anchor {}", a.actuator),
                    message: "given twice".into(),
                });
            }
            seen[spec.index] = true;
            if let Some(r) = a.pad_radius_m
                && !(r.is_finite() && r >= 0.0)
            {
                return Err(MjcfError::Invalid {
                    field: format!("anchor {}.pad_radius_m", a.actuator),
                    message: format!("expected a radius >= 0 m, got {r}"),
                });
            }
            if a.pull.iter().map(|x| x * x).sum::<f64>() < 1e-12 {
                return Err(MjcfError::Invalid {
                    field: format!("anchor {}", a.actuator),
                    message: "pull direction is zero".into(),
                });
            }
        }
        for spec in ACTUATORS.iter().take(FACIAL_COUNT) {
            let needed = !spec.name.ends_with("_r") && spec.name != "jaw_open";
            if needed && !seen[spec.index] {
                return Err(MjcfError::Invalid {
                    field: "anchor".into(),
                    message: format!("missing anchor for {}", spec.name),
                });
            }
        }
        Ok(())
    }

    /// The same robot with every anchor written out (the `_r` ones no longer mirrored but given),
    /// so that each side can be changed on its own.
    pub fn with_explicit_anchors(&self) -> Description {
        let mut d = self.clone();
        d.anchors = self.all_anchors();
        d
    }

    /// Whether the anchors are the mirror images of each other (no `_r` anchor differs from its
    /// mirrored `_l` partner).
    pub fn is_mirror_symmetric(&self) -> bool {
        let mirrored = Description {
            anchors: self
                .anchors
                .iter()
                .filter(|a| !a.actuator.ends_with("_r"))
                .cloned()
                .collect(),
            ..self.clone()
        };
        mirrored.all_anchors() == self.all_anchors()
    }

    /// All 22 linkage anchors (left, midline and the right ones, mirrored unless given), in
    /// actuator order.
    pub fn all_anchors(&self) -> Vec<Anchor> {
        let mut out: Vec<Anchor> = Vec::new();
        for spec in ACTUATORS.iter().take(FACIAL_COUNT) {
            if spec.name == "jaw_open" {
                continue;
            }
            if let Some(a) = self.anchors.iter().find(|a| a.actuator == spec.name) {
                out.push(a.clone());
            } else if let Some(stem) = spec.name.strip_suffix("_r") {
                let left = format!("{stem}_l");
                if let Some(a) = self.anchors.iter().find(|a| a.actuator == left) {
                    out.push(Anchor {
                        actuator: spec.name.to_string(),
                        uv_m: [-a.uv_m[0], a.uv_m[1]],
                        pull: [a.pull[0], -a.pull[1], a.pull[2]],
                        mount: a.mount,
                        lip: a.lip,
                        pad_radius_m: a.pad_radius_m,
                    });
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_description_is_valid_and_round_trips() {
        let d = Description::embedded();
        assert_eq!(d.all_anchors().len(), 22);
        let text = d.to_toml().unwrap();
        let back = Description::from_toml_str(&text, Path::new("x.toml")).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn unknown_actuator_in_anchor_is_a_named_error() {
        let text = EMBEDDED_TOML.replace("\"brow_inner_raise_l\"", "\"brow_wiggle_l\"");
        let err = Description::from_toml_str(&text, Path::new("bad.toml")).unwrap_err();
        assert!(err.to_string().contains("brow_wiggle_l"), "{err}");
    }

    #[test]
    fn malformed_toml_names_the_file() {
        let err = Description::from_toml_str("robot_id = ", Path::new("broken.toml")).unwrap_err();
        assert!(err.to_string().contains("broken.toml"), "{err}");
    }

    #[test]
    fn an_explicit_right_anchor_overrides_the_mirror() {
        let d = Description::embedded();
        assert!(d.is_mirror_symmetric());
        let mut e = d.with_explicit_anchors();
        assert_eq!(
            e.all_anchors(),
            d.all_anchors(),
            "writing the mirror out changes nothing"
        );
        let r = e
            .anchors
            .iter_mut()
            .find(|a| a.actuator == "cheek_raise_r")
            .unwrap();
        r.uv_m[1] += 0.002;
        r.pull[1] -= 0.2;
        e.validate().unwrap();
        assert!(!e.is_mirror_symmetric());
        let all = e.all_anchors();
        let l = all.iter().find(|a| a.actuator == "cheek_raise_l").unwrap();
        let r = all.iter().find(|a| a.actuator == "cheek_raise_r").unwrap();
        assert!(
            (r.uv_m[1] - l.uv_m[1] - 0.002).abs() < 1e-12,
            "{r:?} vs {l:?}"
        );
        // Survives the TOML round trip.
        let back = Description::from_toml_str(&e.to_toml().unwrap(), Path::new("x.toml")).unwrap();
        assert_eq!(back.all_anchors(), all);
    }

    #[test]
    fn a_right_anchor_on_the_left_side_is_rejected() {
        let mut e = Description::embedded().with_explicit_anchors();
        let r = e
            .anchors
            .iter_mut()
            .find(|a| a.actuator == "cheek_raise_r")
            .unwrap();
        r.uv_m[0] = 0.03;
        let err = e.validate().unwrap_err().to_string();
        assert!(
            err.contains("cheek_raise_r") && err.contains("y <= 0"),
            "{err}"
        );
    }

    #[test]
    fn negative_stiffness_is_rejected() {
        let mut d = Description::embedded();
        d.silicone.young_pa = -1.0;
        assert!(d.validate().unwrap_err().to_string().contains("young_pa"));
    }
}
