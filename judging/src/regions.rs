//! Which of the iBUG 68 landmarks show each facial actuator's work.
//!
//! iBUG numbers the subject's right side first (points 17-21 are the right brow, 36-41 the right
//! eye). The robot's right (`_r`, −y in the head frame) is the image's left, and so is the subject's
//! right: an actuator's side is the iBUG side of the same name.

use facetwin_mjcf::actuators::{ActuatorSpec, Region, Side};

const BROW_R: &[usize] = &[17, 18, 19, 20, 21];
const BROW_L: &[usize] = &[22, 23, 24, 25, 26];
const LOWER_LID_R: &[usize] = &[40, 41];
const LOWER_LID_L: &[usize] = &[46, 47];
const NOSTRIL_R: &[usize] = &[31, 32];
const NOSTRIL_L: &[usize] = &[34, 35];
const MOUTH_R: &[usize] = &[48, 49, 50, 58, 59, 60, 61, 67];
const MOUTH_L: &[usize] = &[52, 53, 54, 55, 56, 63, 64, 65];
const CHIN: &[usize] = &[6, 7, 8, 9, 10];
const LOWER_LIP: &[usize] = &[55, 56, 57, 58, 59, 65, 66, 67];

fn mouth() -> Vec<usize> {
    (48..68).collect()
}

/// The landmark indices of an actuator's region, and a short name for them.
pub fn region_landmarks(a: &ActuatorSpec) -> (&'static str, Vec<usize>) {
    let side = |r: &[usize], l: &[usize]| -> Vec<usize> {
        match a.side {
            Side::Right => r.to_vec(),
            Side::Left => l.to_vec(),
            Side::Midline => [r, l].concat(),
        }
    };
    match a.region {
        Region::Brows => ("brow", side(BROW_R, BROW_L)),
        Region::Nasolabial => (
            "nostril+mouth",
            [side(NOSTRIL_R, NOSTRIL_L), side(MOUTH_R, MOUTH_L)].concat(),
        ),
        Region::Cheeks => (
            "lower lid+mouth",
            [side(LOWER_LID_R, LOWER_LID_L), side(MOUTH_R, MOUTH_L)].concat(),
        ),
        Region::Lips if a.side == Side::Midline => ("mouth", mouth()),
        Region::Lips => ("mouth side", side(MOUTH_R, MOUTH_L)),
        Region::Chin => ("chin+lower lip", [CHIN, LOWER_LIP].concat()),
        Region::Jaw => ("jaw+mouth", [CHIN, &mouth()[..]].concat()),
        Region::Eyes | Region::Eyelids => ("eyes", (36..48).collect()),
        Region::Neck => ("all", (0..68).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use facetwin_mjcf::actuators::{ACTUATORS, FACIAL_COUNT};

    #[test]
    fn every_facial_actuator_has_landmarks_on_its_own_side() {
        for a in &ACTUATORS[..FACIAL_COUNT] {
            let (_, idx) = region_landmarks(a);
            assert!(!idx.is_empty(), "{}", a.name);
            assert!(idx.iter().all(|&i| i < 68), "{}", a.name);
        }
        let l = region_landmarks(
            facetwin_mjcf::actuators::actuator_by_name("brow_inner_raise_l").unwrap(),
        )
        .1;
        assert_eq!(l, BROW_L);
    }
}
