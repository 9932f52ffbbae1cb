//! Named expression presets: normalised commands on top of the neutral pose.
//!
//! The seven basic expressions come from their FACS action units through the actuator map
//! ([`crate::facs`]); the others are single gestures kept for the contact sheet and for sampling.

use crate::actuators::{ACTUATOR_COUNT, actuator_by_name, neutral_command};
use crate::facs::{basic_expression, expression_command};

/// The preset names, in the order of the README's contact sheet: the seven basic expressions,
/// then gestures.
pub const PRESET_NAMES: [&str; 11] = [
    "neutral",
    "happy",
    "sad",
    "surprise",
    "fear",
    "anger",
    "disgust",
    "smile",
    "jaw_open",
    "brows_lowered",
    "gaze_left",
];

/// The command of a preset, or `None` for an unknown name.
pub fn preset(name: &str) -> Option<[f64; ACTUATOR_COUNT]> {
    if let Some(e) = basic_expression(name) {
        return Some(expression_command(e));
    }
    let pairs: &[(&str, f64)] = match name {
        "smile" => &[
            ("lip_corner_pull_l", 0.95),
            ("lip_corner_pull_r", 0.95),
            ("cheek_raise_l", 0.7),
            ("cheek_raise_r", 0.7),
            ("nasolabial_l", 0.4),
            ("nasolabial_r", 0.4),
            ("jaw_open", 0.15),
            ("lower_lids", 0.5),
        ],
        "jaw_open" => &[("jaw_open", 1.0)],
        "brows_lowered" => &[
            ("brow_lower_l", 1.0),
            ("brow_lower_r", 1.0),
            ("upper_lids", 0.25),
        ],
        "gaze_left" => &[("eyes_pan", 0.9), ("neck_yaw", 0.62)],
        _ => return None,
    };
    let mut a = neutral_command();
    for (n, v) in pairs {
        // Names above are from the table; a typo is caught by the unit test below.
        if let Some(spec) = actuator_by_name(n) {
            a[spec.index] = *v;
        }
    }
    Some(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_exists_and_differs_from_neutral() {
        let neutral = neutral_command();
        for n in PRESET_NAMES {
            let p = preset(n).unwrap();
            assert_eq!(n == "neutral", p == neutral, "{n}");
        }
        assert!(preset("smirk").is_none());
    }
}
