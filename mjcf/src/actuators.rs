//! The actuator map of Pengrui: 32 stepper actuators, in the order of `../shared/design.md`.
//!
//! Index `i` is the position in every command vector; the serial node id is `i + 1`. Each actuator
//! has a travel range in SI units (metres for linear linkages, radians for rotary ones), a neutral
//! pose as a normalised value, and the stepper parameters that turn SI travel into motor steps.
//! Steps are only used by the bus code; everything else speaks normalised commands or SI.

use serde::{Deserialize, Serialize};

/// Number of actuators on the robot.
pub const ACTUATOR_COUNT: usize = 32;
/// Number of facial actuators (indices `0..FACIAL_COUNT`), the ones ETM/ETM-INV use by default.
pub const FACIAL_COUNT: usize = 23;

/// What a linkage moves: a linear anchor travel (m) or a rotation (rad).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// The anchor pad slides along its pull direction; SI unit metre.
    Linear,
    /// A joint turns; SI unit radian.
    Rotary,
}

impl Motion {
    /// SI unit symbol of this motion.
    pub fn unit(self) -> &'static str {
        match self {
            Motion::Linear => "m",
            Motion::Rotary => "rad",
        }
    }
}

/// Facial region of an actuator (for tests, plots and default subsets).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    Brows,
    Nasolabial,
    Cheeks,
    Lips,
    Chin,
    Jaw,
    Eyes,
    Eyelids,
    Neck,
}

/// Side of the face an actuator acts on. `Left` is the robot's own left (+y in the head frame),
/// which appears on the right of a camera image facing the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
    Midline,
}

/// Static facts about one actuator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorSpec {
    /// Index in the command vector (0..32).
    pub index: usize,
    /// Stable name, e.g. `lip_corner_pull_l`.
    pub name: &'static str,
    pub region: Region,
    pub side: Side,
    pub motion: Motion,
    /// Travel at normalised command 0, in SI (m or rad).
    pub min_si: f64,
    /// Travel at normalised command 1, in SI (m or rad).
    pub max_si: f64,
    /// Normalised command of the neutral (home) pose.
    pub neutral: f64,
    /// Motor full steps per revolution.
    pub steps_per_rev: u32,
    /// Driver microstepping.
    pub microsteps: u32,
    /// Linkage ratio: SI travel per motor revolution (m/rev or rad/rev).
    pub si_per_rev: f64,
    /// Maximum linkage speed (SI/s).
    pub max_speed_si: f64,
    /// Maximum linkage acceleration (SI/s^2).
    pub max_accel_si: f64,
}

impl ActuatorSpec {
    /// Serial node id on the bus (1..=32).
    pub fn node_id(&self) -> u8 {
        // index < 32 by construction of the table, so this cannot truncate.
        (self.index + 1) as u8
    }

    /// True for the 23 facial actuators.
    pub fn is_facial(&self) -> bool {
        self.index < FACIAL_COUNT
    }

    /// SI travel per microstep.
    pub fn si_per_step(&self) -> f64 {
        self.si_per_rev / f64::from(self.steps_per_rev * self.microsteps)
    }

    /// Normalised command (0..1) to SI travel.
    pub fn to_si(&self, normalised: f64) -> f64 {
        self.min_si + normalised * (self.max_si - self.min_si)
    }

    /// SI travel to normalised command (not clamped).
    pub fn to_normalised(&self, si: f64) -> f64 {
        (si - self.min_si) / (self.max_si - self.min_si)
    }

    /// Neutral pose in SI.
    pub fn neutral_si(&self) -> f64 {
        self.to_si(self.neutral)
    }
}

const LIN_STEPS: u32 = 200;
const MICRO: u32 = 16;
/// Lead of the linear linkages: 8 mm of anchor travel per motor revolution.
const LIN_LEAD_M: f64 = 0.008;
/// Rotary linkages: a 5:1 reduction, 2π/5 rad per motor revolution.
const ROT_PER_REV: f64 = std::f64::consts::TAU / 5.0;

const fn lin(
    index: usize,
    name: &'static str,
    region: Region,
    side: Side,
    travel_m: f64,
) -> ActuatorSpec {
    ActuatorSpec {
        index,
        name,
        region,
        side,
        motion: Motion::Linear,
        min_si: 0.0,
        max_si: travel_m,
        neutral: 0.0,
        steps_per_rev: LIN_STEPS,
        microsteps: MICRO,
        si_per_rev: LIN_LEAD_M,
        max_speed_si: 0.08,
        max_accel_si: 2.0,
    }
}

#[allow(clippy::too_many_arguments)]
const fn rot(
    index: usize,
    name: &'static str,
    region: Region,
    side: Side,
    min_rad: f64,
    max_rad: f64,
    neutral: f64,
    max_speed: f64,
) -> ActuatorSpec {
    ActuatorSpec {
        index,
        name,
        region,
        side,
        motion: Motion::Rotary,
        min_si: min_rad,
        max_si: max_rad,
        neutral,
        steps_per_rev: LIN_STEPS,
        microsteps: MICRO,
        si_per_rev: ROT_PER_REV,
        max_speed_si: max_speed,
        max_accel_si: max_speed * 20.0,
    }
}

use Region::*;
use Side::*;

/// The 32 actuators, index = position in the table.
pub static ACTUATORS: [ActuatorSpec; ACTUATOR_COUNT] = [
    lin(0, "brow_inner_raise_l", Brows, Left, 0.012),
    lin(1, "brow_inner_raise_r", Brows, Right, 0.012),
    lin(2, "brow_outer_raise_l", Brows, Left, 0.012),
    lin(3, "brow_outer_raise_r", Brows, Right, 0.012),
    lin(4, "brow_lower_l", Brows, Left, 0.012),
    lin(5, "brow_lower_r", Brows, Right, 0.012),
    lin(6, "nasolabial_l", Nasolabial, Left, 0.007),
    lin(7, "nasolabial_r", Nasolabial, Right, 0.007),
    lin(8, "cheek_raise_l", Cheeks, Left, 0.008),
    lin(9, "cheek_raise_r", Cheeks, Right, 0.008),
    lin(10, "lip_corner_pull_l", Lips, Left, 0.010),
    lin(11, "lip_corner_pull_r", Lips, Right, 0.010),
    lin(12, "lip_corner_depress_l", Lips, Left, 0.010),
    lin(13, "lip_corner_depress_r", Lips, Right, 0.010),
    lin(14, "lip_stretch_l", Lips, Left, 0.012),
    lin(15, "lip_stretch_r", Lips, Right, 0.012),
    lin(16, "lip_pucker_l", Lips, Left, 0.008),
    lin(17, "lip_pucker_r", Lips, Right, 0.008),
    lin(18, "upper_lip_raise", Lips, Midline, 0.007),
    lin(19, "lower_lip_depress", Lips, Midline, 0.006),
    lin(20, "chin_raise", Chin, Midline, 0.008),
    rot(21, "jaw_open", Jaw, Midline, 0.0, 0.25, 0.0, 2.0),
    lin(22, "lip_press", Lips, Midline, 0.005),
    rot(23, "eyes_pan", Eyes, Midline, -0.5, 0.5, 0.5, 6.0),
    rot(24, "eyes_tilt", Eyes, Midline, -0.35, 0.35, 0.5, 6.0),
    rot(25, "eyes_vergence", Eyes, Midline, 0.0, 0.2, 0.0, 3.0),
    rot(26, "upper_lids", Eyelids, Midline, 0.0, 0.9, 0.0, 10.0),
    rot(27, "lower_lids", Eyelids, Midline, 0.0, 0.35, 0.0, 6.0),
    rot(28, "neck_yaw", Neck, Midline, -0.6, 0.6, 0.5, 2.0),
    rot(29, "neck_pitch", Neck, Midline, -0.3, 0.3, 0.5, 1.5),
    rot(30, "neck_roll", Neck, Midline, -0.25, 0.25, 0.5, 1.5),
    rot(31, "head_nod", Neck, Midline, -0.25, 0.25, 0.5, 1.5),
];

/// Looks an actuator up by name.
pub fn actuator_by_name(name: &str) -> Option<&'static ActuatorSpec> {
    ACTUATORS.iter().find(|a| a.name == name)
}

/// The normalised neutral command for all 32 actuators.
pub fn neutral_command() -> [f64; ACTUATOR_COUNT] {
    let mut a = [0.0; ACTUATOR_COUNT];
    for (slot, spec) in a.iter_mut().zip(ACTUATORS.iter()) {
        *slot = spec.neutral;
    }
    a
}

/// The mirror partner of an actuator (`_l` ↔ `_r`), if it has one.
pub fn mirror_of(spec: &ActuatorSpec) -> Option<&'static ActuatorSpec> {
    let partner = if let Some(stem) = spec.name.strip_suffix("_l") {
        format!("{stem}_r")
    } else if let Some(stem) = spec.name.strip_suffix("_r") {
        format!("{stem}_l")
    } else {
        return None;
    };
    actuator_by_name(&partner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_indices_match_positions_and_names_are_unique() {
        for (i, a) in ACTUATORS.iter().enumerate() {
            assert_eq!(a.index, i, "{}", a.name);
            assert_eq!(a.node_id() as usize, i + 1);
            assert!(a.max_si > a.min_si, "{}", a.name);
            assert!((0.0..=1.0).contains(&a.neutral), "{}", a.name);
        }
        let mut names: Vec<_> = ACTUATORS.iter().map(|a| a.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ACTUATOR_COUNT);
        assert_eq!(
            ACTUATORS.iter().filter(|a| a.is_facial()).count(),
            FACIAL_COUNT
        );
    }

    #[test]
    fn every_sided_actuator_has_a_mirror_partner_of_the_same_kind() {
        for a in ACTUATORS.iter().filter(|a| a.side != Side::Midline) {
            let m = mirror_of(a).unwrap_or_else(|| panic!("{} has no partner", a.name));
            assert_ne!(m.side, a.side);
            assert_eq!(
                (m.min_si, m.max_si, m.motion),
                (a.min_si, a.max_si, a.motion)
            );
        }
    }

    #[test]
    fn normalisation_round_trips() {
        let a = actuator_by_name("neck_yaw").unwrap();
        assert_eq!(a.to_si(0.5), 0.0);
        assert!((a.to_normalised(a.to_si(0.25)) - 0.25).abs() < 1e-12);
        assert!(a.si_per_step() > 0.0);
    }
}
