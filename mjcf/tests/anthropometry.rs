//! Guards the face's proportions (adult norms after Farkas) and that the landmarks lie on the
//! features they name; `examples/anthropometry.rs` prints the README table from the same numbers.

use facetwin_mjcf::Description;
use facetwin_mjcf::face::SlitSide;
use facetwin_mjcf::landmarks::{anthropometry, landmark_params};

#[test]
fn face_proportions_stay_within_ten_percent_of_adult_norms() {
    let d = Description::embedded();
    let measures = anthropometry(&d.face);
    assert!(measures.len() >= 10);
    for m in &measures {
        assert!(
            m.deviation().abs() <= 0.10,
            "{} ({}): model {:.1} mm vs target {:.1} mm",
            m.name,
            m.pair,
            m.model_mm,
            m.target_male_mm
        );
    }
}

#[test]
fn head_outline_has_a_jaw_line_and_a_chin() {
    let s = Description::embedded().face;
    let zy = s.outline_half_width(s.zygion_v_m);
    let go = s.outline_half_width(s.jaw_angle_v_m);
    // The jaw line from gonion to the chin is straight (a line, not an egg's curve): halfway
    // along it the width is the mean of its ends.
    let chin_v = s.chin_m + 0.6 * s.chin_half_width_m;
    let mid = s.outline_half_width(0.5 * (chin_v + s.jaw_angle_v_m));
    let chin = s.outline_half_width(chin_v);
    assert!(
        go < 0.8 * zy && chin < 0.5 * go,
        "zy {zy} go {go} chin {chin}"
    );
    assert!(
        (mid - 0.5 * (go + chin)).abs() < 0.001,
        "jaw line bows: {mid} vs {}",
        0.5 * (go + chin)
    );
}

#[test]
fn eye_brow_and_lip_landmarks_lie_on_their_features() {
    let s = Description::embedded().face;
    let p = landmark_params(&s);
    // Eyes 36-47: on the lid margins and canthi (just outside the opening, on the skin).
    for (i, (uv, _, name)) in p.iter().enumerate().take(48).skip(36) {
        let level = s.eye_level(uv[0], uv[1]);
        assert!(
            (1.0..1.15).contains(&level),
            "{name} ({i}) eye level {level}"
        );
    }
    // Brows 17-26: on the brow's centre line (where the texture draws the brow).
    for (i, (uv, _, name)) in p.iter().enumerate().take(27).skip(17) {
        let centre = s.brow_centre_v(uv[0].abs()).expect("on the brow");
        assert!((uv[1] - centre).abs() < 1e-9, "{name} ({i})");
    }
    // Outer lips 48-59: on the vermilion border (the corners on the slit).
    for (i, (uv, side, name)) in p.iter().enumerate().take(60).skip(48) {
        assert_eq!(*side, SlitSide::None);
        let on_upper = (uv[1] - s.vermilion_upper_v(uv[0])).abs() < 1e-9;
        let on_lower = (uv[1] - s.vermilion_lower_v(uv[0])).abs() < 1e-9;
        assert!(on_upper || on_lower, "{name} ({i}) at {uv:?}");
    }
    // Upper outer lip points above the slit, lower ones below it.
    assert!(p[51].0[1] > s.mouth_v_m + 0.006 && p[57].0[1] < s.mouth_v_m - 0.008);
}
