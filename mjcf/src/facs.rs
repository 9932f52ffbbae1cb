//! FACS action units through the actuator map, and the seven basic expressions built from them.
//!
//! An action unit (Ekman & Friesen's Facial Action Coding System) is the visible effect of one
//! muscle or muscle group. [`action_unit`] says which of the twin's linkages stand for it and how
//! far each goes at full (E) intensity. [`BASIC_EXPRESSIONS`] lists the prototypes of the six basic
//! emotions as sets of action units (EMFACS, the prototypes most often cited from Ekman & Friesen's
//! tables) plus neutral; [`expression_command`] turns one into a normalised command.
//!
//! What the twin cannot show is left out and said so: AU5 (upper lid raiser) needs lids that open
//! beyond the neutral aperture, and the twin's neutral lids are already at their most open stop.

use crate::actuators::{ACTUATOR_COUNT, actuator_by_name, neutral_command};

/// The actuators (and their normalised command at full intensity) that stand for an action unit,
/// or `None` for an action unit the twin does not have.
pub fn action_unit(au: u8) -> Option<&'static [(&'static str, f64)]> {
    let map: &'static [(&'static str, f64)] = match au {
        // Inner brow raiser (frontalis, pars medialis).
        1 => &[("brow_inner_raise_l", 1.0), ("brow_inner_raise_r", 1.0)],
        // Outer brow raiser (frontalis, pars lateralis).
        2 => &[("brow_outer_raise_l", 1.0), ("brow_outer_raise_r", 1.0)],
        // Brow lowerer (corrugator, depressor supercilii, procerus).
        4 => &[("brow_lower_l", 1.0), ("brow_lower_r", 1.0)],
        // Cheek raiser (orbicularis oculi, pars orbitalis): the cheek rises and narrows the eye
        // from below.
        6 => &[
            ("cheek_raise_l", 1.0),
            ("cheek_raise_r", 1.0),
            ("lower_lids", 0.4),
        ],
        // Lid tightener (orbicularis oculi, pars palpebralis).
        7 => &[("lower_lids", 0.7), ("upper_lids", 0.15)],
        // Nose wrinkler (levator labii superioris alaeque nasi): the nasolabial fold deepens and
        // the upper lip rises a little.
        9 => &[
            ("nasolabial_l", 1.0),
            ("nasolabial_r", 1.0),
            ("upper_lip_raise", 0.4),
        ],
        // Upper lip raiser (levator labii superioris).
        10 => &[
            ("upper_lip_raise", 1.0),
            ("nasolabial_l", 0.5),
            ("nasolabial_r", 0.5),
        ],
        // Lip corner puller (zygomaticus major).
        12 => &[("lip_corner_pull_l", 1.0), ("lip_corner_pull_r", 1.0)],
        // Lip corner depressor (depressor anguli oris).
        15 => &[("lip_corner_depress_l", 1.0), ("lip_corner_depress_r", 1.0)],
        // Lower lip depressor (depressor labii inferioris).
        16 => &[("lower_lip_depress", 1.0)],
        // Chin raiser (mentalis).
        17 => &[("chin_raise", 1.0)],
        // Lip puckerer (incisivii).
        18 => &[("lip_pucker_l", 1.0), ("lip_pucker_r", 1.0)],
        // Lip stretcher (risorius, platysma).
        20 => &[("lip_stretch_l", 1.0), ("lip_stretch_r", 1.0)],
        // Lip tightener and lip pressor (orbicularis oris).
        23 => &[("lip_press", 0.6)],
        24 => &[("lip_press", 1.0)],
        // Lips part, jaw drop, mouth stretch.
        25 => &[("lower_lip_depress", 0.3)],
        26 => &[("jaw_open", 0.45)],
        27 => &[("jaw_open", 1.0)],
        _ => return None,
    };
    Some(map)
}

/// One basic expression as action units with their intensities (0..1, FACS E = 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasicExpression {
    /// The class name, as the seven-class expression judges spell it.
    pub name: &'static str,
    /// `(action unit, intensity)`.
    pub action_units: &'static [(u8, f64)],
}

/// Neutral and the prototypes of the six basic emotions.
pub const BASIC_EXPRESSIONS: [BasicExpression; 7] = [
    BasicExpression {
        name: "neutral",
        action_units: &[],
    },
    // Happiness: 6 + 12 (lips parted a little, as in a broad smile).
    BasicExpression {
        name: "happy",
        action_units: &[(6, 1.0), (12, 1.0), (25, 1.0)],
    },
    // Sadness: 1 + 4 + 15 (+ 17).
    BasicExpression {
        name: "sad",
        action_units: &[(1, 1.0), (4, 0.6), (15, 1.0), (17, 0.5)],
    },
    // Surprise: 1 + 2 + 5B + 26 (the twin has no AU5).
    BasicExpression {
        name: "surprise",
        action_units: &[(1, 1.0), (2, 1.0), (5, 0.5), (26, 1.0)],
    },
    // Fear: 1 + 2 + 4 + 5 + 7 + 20 + 26.
    BasicExpression {
        name: "fear",
        action_units: &[
            (1, 1.0),
            (2, 0.6),
            (4, 0.6),
            (5, 1.0),
            (7, 0.5),
            (20, 1.0),
            (26, 0.8),
        ],
    },
    // Anger: 4 + 5 + 7 + 23 (+ 24).
    BasicExpression {
        name: "anger",
        action_units: &[(4, 1.0), (5, 1.0), (7, 1.0), (23, 1.0), (24, 0.6)],
    },
    // Disgust: 9 + 15 + 16 (+ 10).
    BasicExpression {
        name: "disgust",
        action_units: &[(9, 1.0), (10, 0.6), (15, 0.6), (16, 0.5)],
    },
];

/// The basic expression of that name.
pub fn basic_expression(name: &str) -> Option<&'static BasicExpression> {
    BASIC_EXPRESSIONS.iter().find(|e| e.name == name)
}

/// The normalised command of a set of action units on top of the neutral pose. Where two action
/// units drive one actuator, the larger command wins (one linkage cannot go two places). Action
/// units the twin does not have are skipped.
pub fn action_units_command(action_units: &[(u8, f64)]) -> [f64; ACTUATOR_COUNT] {
    let mut a = neutral_command();
    let mut set = [false; ACTUATOR_COUNT];
    for &(au, intensity) in action_units {
        for &(name, full) in action_unit(au).unwrap_or(&[]) {
            // Names above are from the actuator table; a typo is caught by the unit test below.
            if let Some(spec) = actuator_by_name(name) {
                let v = (full * intensity).clamp(0.0, 1.0);
                let slot = &mut a[spec.index];
                *slot = if set[spec.index] { slot.max(v) } else { v };
                set[spec.index] = true;
            }
        }
    }
    a
}

/// The normalised command of a basic expression.
pub fn expression_command(e: &BasicExpression) -> [f64; ACTUATOR_COUNT] {
    action_units_command(e.action_units)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_action_unit_names_real_actuators() {
        for au in 0..=30u8 {
            for (name, full) in action_unit(au).unwrap_or(&[]) {
                assert!(actuator_by_name(name).is_some(), "AU{au}: {name}");
                assert!((0.0..=1.0).contains(full), "AU{au}: {name} {full}");
            }
        }
    }

    #[test]
    fn expressions_differ_from_each_other_and_only_neutral_is_neutral() {
        let cmds: Vec<_> = BASIC_EXPRESSIONS.iter().map(expression_command).collect();
        for (i, e) in BASIC_EXPRESSIONS.iter().enumerate() {
            assert_eq!(
                e.name == "neutral",
                cmds[i] == neutral_command(),
                "{}",
                e.name
            );
            for j in 0..i {
                assert_ne!(
                    cmds[i], cmds[j],
                    "{} == {}",
                    e.name, BASIC_EXPRESSIONS[j].name
                );
            }
        }
    }

    #[test]
    fn happy_pulls_the_lip_corners_and_anger_lowers_the_brows() {
        let idx = |n: &str| actuator_by_name(n).map(|s| s.index).unwrap();
        let happy = expression_command(basic_expression("happy").unwrap());
        assert_eq!(happy[idx("lip_corner_pull_l")], 1.0);
        assert_eq!(happy[idx("brow_lower_l")], 0.0);
        let anger = expression_command(basic_expression("anger").unwrap());
        assert_eq!(anger[idx("brow_lower_r")], 1.0);
        assert_eq!(anger[idx("lip_corner_pull_r")], 0.0);
    }
}
