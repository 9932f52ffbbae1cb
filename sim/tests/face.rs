//! Behaviour of the face twin that users rely on: each actuator moves what it should, mirror
//! symmetry, determinism, settling from random poses, stiffness, and clear errors.

use std::path::PathBuf;

use facetwin_mjcf::actuators::{
    ACTUATORS, FACIAL_COUNT, Side, actuator_by_name, mirror_of, neutral_command,
};
use facetwin_mjcf::landmarks::mirror_index;
use facetwin_mjcf::vec3::dist;
use facetwin_sim::{FaceSim, SettleOptions, SimError};
use rand::{Rng, SeedableRng};

fn model_path() -> PathBuf {
    manifest_dir().join("../mjcf/generated/pengrui.xml")
}

fn settled(sim: &mut FaceSim) {
    let r = sim
        .settle(&SettleOptions {
            max_steps: 400,
            ..SettleOptions::default()
        })
        .expect("no divergence");
    assert!(r.settled, "did not settle: {r:?}");
}

fn pose(sim: &mut FaceSim, a: &[f64; 32]) -> Vec<[f64; 3]> {
    sim.set_command(a).unwrap();
    settled(sim);
    sim.landmarks(224, 224).world_m
}

/// Landmarks of the region an actuator acts on (iBUG indices), for the robot's left side.
fn region_left(name: &str) -> Vec<usize> {
    let stem = name.trim_end_matches("_l").trim_end_matches("_r");
    match stem {
        "brow_inner_raise" | "brow_outer_raise" | "brow_lower" => (22..=26).collect(),
        "nasolabial" => vec![35, 52, 53, 54, 12, 13],
        "cheek_raise" => vec![12, 13, 14, 46, 47, 54, 35],
        "chin_raise" => vec![6, 7, 8, 9, 10, 56, 57, 58],
        "lip_corner_pull" | "lip_corner_depress" | "lip_stretch" | "lip_pucker" => {
            vec![52, 53, 54, 55, 56, 63, 64, 65]
        }
        _ => (48..68).collect(),
    }
}

fn mirror_region(v: &[usize]) -> Vec<usize> {
    // Right-side regions are the mirror images of the left ones.
    v.iter().map(|&i| mirror_index(i)).collect()
}

#[test]
fn every_facial_actuator_moves_its_region_and_not_the_far_side() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let neutral = neutral_command();
    let rest = pose(&mut sim, &neutral);
    for spec in ACTUATORS.iter().take(FACIAL_COUNT) {
        let mut a = neutral;
        a[spec.index] = 1.0;
        sim.reset();
        pose(&mut sim, &neutral);
        let moved = pose(&mut sim, &a);
        let region = match spec.side {
            Side::Right => mirror_region(&region_left(spec.name)),
            _ => region_left(spec.name),
        };
        let near = region
            .iter()
            .map(|&i| dist(moved[i], rest[i]))
            .fold(0.0, f64::max);
        // Every facial actuator, no exemptions: at full command its region moves >= 2 mm.
        let min_m = 0.002;
        assert!(
            near >= min_m,
            "{}: region moved only {:.2} mm",
            spec.name,
            near * 1e3
        );
        if spec.side != Side::Midline {
            // The far side: landmarks at least 20 mm across the midline from the actuator's side.
            let sign = if spec.side == Side::Left { 1.0 } else { -1.0 };
            let far = (0..68)
                .filter(|&i| rest[i][1] * sign < -0.02)
                .map(|i| dist(moved[i], rest[i]))
                .fold(0.0, f64::max);
            assert!(
                far < 0.35 * near,
                "{}: far side moved {:.2} mm vs {:.2} mm near",
                spec.name,
                far * 1e3,
                near * 1e3
            );
        }
    }
}

#[test]
fn left_right_pairs_give_mirror_image_displacements() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let neutral = neutral_command();
    let rest = pose(&mut sim, &neutral);
    for spec in ACTUATORS.iter().filter(|a| a.side == Side::Left) {
        let partner = mirror_of(spec).unwrap();
        // Each side from the same symmetric start: a membrane pose may depend on its history.
        let mut a = neutral;
        a[spec.index] = 1.0;
        sim.reset();
        pose(&mut sim, &neutral);
        let left = pose(&mut sim, &a);
        let mut b = neutral;
        b[partner.index] = 1.0;
        sim.reset();
        pose(&mut sim, &neutral);
        let right = pose(&mut sim, &b);
        for i in 0..68 {
            let j = mirror_index(i);
            let dl = [
                left[i][0] - rest[i][0],
                left[i][1] - rest[i][1],
                left[i][2] - rest[i][2],
            ];
            let dr = [
                right[j][0] - rest[j][0],
                -(right[j][1] - rest[j][1]),
                right[j][2] - rest[j][2],
            ];
            let err = dist(dl, dr);
            assert!(
                err < 0.0005,
                "{} vs {}: landmark {i} differs by {:.3} mm",
                spec.name,
                partner.name,
                err * 1e3
            );
        }
    }
}

#[test]
fn eye_and_neck_actuators_turn_their_joints_through_their_range() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let checks: &[(&str, &[(&str, f64)])] = &[
        ("eyes_pan", &[("eye_l_yaw", 1.0), ("eye_r_yaw", 1.0)]),
        ("eyes_tilt", &[("eye_l_pitch", 1.0), ("eye_r_pitch", 1.0)]),
        ("upper_lids", &[("lid_upper_l", 1.0), ("lid_upper_r", 1.0)]),
        ("lower_lids", &[("lid_lower_l", 1.0), ("lid_lower_r", 1.0)]),
        ("jaw_open", &[("jaw", 1.0)]),
        ("neck_yaw", &[("neck_yaw", 1.0)]),
        ("neck_pitch", &[("neck_pitch", 1.0)]),
        ("neck_roll", &[("neck_roll", 1.0)]),
        ("head_nod", &[("head_nod", 1.0)]),
    ];
    for (act, joints) in checks {
        let spec = actuator_by_name(act).unwrap();
        for end in [0.0, 1.0] {
            let mut a = neutral_command();
            a[spec.index] = end;
            sim.set_command(&a).unwrap();
            settled(&mut sim);
            let target = spec.to_si(end);
            for (j, coef) in *joints {
                let q = sim.joint_position(j).unwrap();
                assert!(
                    (q - coef * target).abs() < 0.03 * (spec.max_si - spec.min_si) + 0.005,
                    "{act}={end}: joint {j} at {q:.3}, expected {target:.3}"
                );
            }
        }
    }
    // Vergence turns the eyes in opposite directions.
    let spec = actuator_by_name("eyes_vergence").unwrap();
    let mut a = neutral_command();
    a[spec.index] = 1.0;
    sim.set_command(&a).unwrap();
    settled(&mut sim);
    let (l, r) = (
        sim.joint_position("eye_l_yaw").unwrap(),
        sim.joint_position("eye_r_yaw").unwrap(),
    );
    assert!(
        (r - l - 2.0 * spec.max_si).abs() < 0.02 && l < 0.0 && r > 0.0,
        "vergence: l {l:.3} r {r:.3}"
    );
}

#[test]
fn same_command_sequence_gives_bit_identical_skin() {
    let run = || {
        let mut sim = FaceSim::load(&model_path()).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut out = Vec::new();
        for _ in 0..5 {
            let mut a = neutral_command();
            for x in a.iter_mut().take(FACIAL_COUNT) {
                *x = rng.random();
            }
            sim.set_command(&a).unwrap();
            sim.settle(&SettleOptions::default()).unwrap();
            out.extend(
                sim.skin_vertices()
                    .into_iter()
                    .flat_map(|p| p.map(f64::to_bits)),
            );
        }
        out
    };
    assert_eq!(run(), run());
}

#[test]
fn two_hundred_random_commands_settle_without_warning_or_divergence() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for k in 0..200 {
        let mut a = neutral_command();
        for x in a.iter_mut() {
            *x = rng.random();
        }
        sim.set_command(&a).unwrap();
        let r = sim
            .settle(&SettleOptions::default())
            .unwrap_or_else(|e| panic!("command {k}: {e}"));
        assert!(
            r.settled,
            "command {k} did not settle in {} steps (speed {:.2e})",
            r.steps, r.max_speed
        );
    }
}

#[test]
fn stiffer_silicone_holds_the_pads_back_and_spreads_their_motion() {
    let dir = std::env::temp_dir().join(format!("facetwin-stiff-{}", std::process::id()));
    let pull = actuator_by_name("lip_corner_pull_l").unwrap().index;
    let brow = actuator_by_name("brow_inner_raise_l").unwrap().index;
    // (pad travel reached of both linkages, render skin vertices moving > 0.5 mm)
    let response = |young: f64| {
        let mut d = facetwin_mjcf::Description::embedded();
        d.silicone.young_pa = young;
        // A compliant linkage, so that the skin's stiffness shows in how far the pads get.
        d.sim.linear_kp = 1500.0;
        let xml = facetwin_sim::materialise(&d, &dir).unwrap();
        let mut sim = FaceSim::load(&xml).unwrap();
        pose(&mut sim, &neutral_command());
        let rest = sim.skin_vertices();
        let mut a = neutral_command();
        a[pull] = 1.0;
        a[brow] = 1.0;
        pose(&mut sim, &a);
        let moved = sim.skin_vertices();
        let reached = sim.actuator_positions_si();
        let spread = rest
            .iter()
            .zip(&moved)
            .filter(|(r, m)| dist(**m, **r) > 0.0005)
            .count();
        (reached[pull] + reached[brow], spread)
    };
    let (soft_travel, soft_spread) = response(2.0e5);
    let (stiff_travel, stiff_spread) = response(6.0e5);
    let _ = std::fs::remove_dir_all(&dir);
    // The pads get less far against a stiffer skin ...
    assert!(
        stiff_travel < soft_travel * 0.97,
        "pad travel: stiff {:.2} mm vs soft {:.2} mm",
        stiff_travel * 1e3,
        soft_travel * 1e3
    );
    // ... and a stiffer membrane carries their motion farther over its soft-tissue layer.
    assert!(
        stiff_spread > soft_spread,
        "render skin vertices moving > 0.5 mm: stiff {stiff_spread} vs soft {soft_spread}"
    );
}

#[test]
fn bad_commands_and_missing_files_are_clear_errors() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let mut a = neutral_command();
    a[10] = f64::NAN;
    let e = sim.set_command(&a).unwrap_err();
    assert!(
        matches!(e, SimError::BadCommand { .. }) && e.to_string().contains("lip_corner_pull_l"),
        "{e}"
    );
    a[10] = 1.5;
    assert!(sim.set_command(&a).is_err());
    let e = FaceSim::load(std::path::Path::new("/nonexistent/face.xml"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("/nonexistent/face.xml"), "{e}");
}

#[test]
fn landmarks_project_into_the_image_and_the_face_renders() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settled(&mut sim);
    let lm = sim.landmarks(224, 224);
    assert_eq!(lm.pixels.len(), 70);
    let visible = lm.visible.iter().filter(|&&v| v).count();
    assert!(
        visible >= 60,
        "only {visible} of 70 landmarks visible in the frontal view"
    );
    // Subject's right (point 0) appears on the image's left; the chin (8) below the nose tip (30).
    assert!(lm.pixels[0][0] < lm.pixels[16][0] && lm.pixels[8][1] > lm.pixels[30][1]);
    let (img, depth) = sim.render(96, 96).unwrap();
    assert_eq!(img.data.len(), 96 * 96 * 3);
    // The centre pixel is skin (reddish), not the grey backdrop, and nearer than the backdrop.
    let c = (48 * 96 + 48) * 3;
    assert!(
        img.data[c] > img.data[c + 2] + 20,
        "centre pixel {:?}",
        &img.data[c..c + 3]
    );
    assert!(depth[48 * 96 + 48] < 0.6);
}

#[test]
fn appearance_changes_the_picture_and_the_default_restores_it_exactly() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settled(&mut sim);
    // set_appearance recomputes the kinematics of the current state; start from there.
    sim.set_appearance(&facetwin_sim::Appearance::default())
        .unwrap();
    let (nominal, _) = sim.render(96, 96).unwrap();
    let px_nominal = sim.landmarks(96, 96).pixels;
    let look = facetwin_sim::Appearance {
        light_intensity: 0.5,
        backdrop_rgb: Some([0.1, 0.6, 0.1]),
        ..Default::default()
    };
    sim.set_appearance(&look).unwrap();
    let (dim, _) = sim.render(96, 96).unwrap();
    let mean = |img: &facetwin_sim::RgbImage| {
        img.data.iter().map(|&b| f64::from(b)).sum::<f64>() / img.data.len() as f64
    };
    assert!(
        mean(&dim) < mean(&nominal) - 5.0,
        "dimmer: {} vs {}",
        mean(&dim),
        mean(&nominal)
    );
    assert_eq!(
        sim.landmarks(96, 96).pixels,
        px_nominal,
        "lighting does not move landmarks"
    );
    // The camera moves 1 cm to its side: the landmarks shift in the image, consistently with the picture.
    sim.set_appearance(&facetwin_sim::Appearance {
        camera_offset_m: [0.0, 0.01, 0.0],
        ..Default::default()
    })
    .unwrap();
    let shifted = sim.landmarks(96, 96).pixels;
    let dx = shifted[30][0] - px_nominal[30][0];
    assert!(dx.abs() > 0.5, "nose tip moved {dx} px");
    sim.set_appearance(&facetwin_sim::Appearance::default())
        .unwrap();
    let (back, _) = sim.render(96, 96).unwrap();
    assert!(
        back.data == nominal.data,
        "default look restores the nominal picture"
    );
    assert_eq!(sim.landmarks(96, 96).pixels, px_nominal);
    let bad = facetwin_sim::Appearance {
        light_intensity: f64::NAN,
        ..Default::default()
    };
    assert!(matches!(
        sim.set_appearance(&bad),
        Err(SimError::BadAppearance { .. })
    ));
}

#[test]
fn human_scene_with_the_skins_rest_vertices_looks_like_the_twin_at_rest() {
    let mut twin = FaceSim::load(&model_path()).unwrap();
    let mut human = FaceSim::load_human_scene(&model_path()).unwrap();
    twin.set_antialias_samples(0);
    human.set_antialias_samples(0);
    let rest = twin.skin_vertices();
    human
        .set_human_face(&rest, &facetwin_sim::HumanPose::default())
        .unwrap();
    let a = twin.render_rgb(96, 96).unwrap();
    let b = human.render_rgb(96, 96).unwrap();
    let mad = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (i32::from(*x) - i32::from(*y)).abs() as f64)
        .sum::<f64>()
        / a.data.len() as f64;
    assert!(mad < 4.0, "mean absolute difference {mad} levels");
    // Reshaping moves the picture: push the face 1 cm forward.
    let moved: Vec<[f64; 3]> = rest.iter().map(|p| [p[0] + 0.01, p[1], p[2]]).collect();
    human
        .set_human_face(&moved, &facetwin_sim::HumanPose::default())
        .unwrap();
    let c = human.render_rgb(96, 96).unwrap();
    assert!(c.data != b.data);
    assert!(
        human
            .set_human_face(&rest[..10], &facetwin_sim::HumanPose::default())
            .is_err(),
        "wrong vertex count is an error"
    );
    assert!(
        twin.set_human_face(&rest, &facetwin_sim::HumanPose::default())
            .is_err(),
        "the twin itself is not a human scene"
    );
}

/// A run that alternates between two frame sizes (an evaluation rendering for its EDM and, larger,
/// for the expression judge) keeps one renderer per size. Each must show the face as it is now:
/// a reshape made while the other size's renderer was in use reaches this one too, and a frame
/// is the same whichever sizes were rendered before it.
#[test]
fn frames_of_two_alternating_sizes_show_the_current_face_in_each() {
    let mut twin = FaceSim::load(&model_path()).unwrap();
    let rest = twin.skin_vertices();
    let moved: Vec<[f64; 3]> = rest.iter().map(|p| [p[0] + 0.01, p[1], p[2]]).collect();
    let pose = facetwin_sim::HumanPose::default();

    let mut alternating = FaceSim::load_human_scene(&model_path()).unwrap();
    alternating.set_antialias_samples(0);
    alternating.set_human_face(&rest, &pose).unwrap();
    let small_rest = alternating.render_rgb(64, 64).unwrap();
    let large_rest = alternating.render_rgb(96, 96).unwrap();
    // Reshaped while the 96 px renderer was the last used: the 64 px one must upload it too.
    alternating.set_human_face(&moved, &pose).unwrap();
    let small_moved = alternating.render_rgb(64, 64).unwrap();
    let large_moved = alternating.render_rgb(96, 96).unwrap();
    alternating.set_human_face(&rest, &pose).unwrap();
    let large_rest_again = alternating.render_rgb(96, 96).unwrap();

    let mut fresh = FaceSim::load_human_scene(&model_path()).unwrap();
    fresh.set_antialias_samples(0);
    fresh.set_human_face(&moved, &pose).unwrap();
    let small_moved_fresh = fresh.render_rgb(64, 64).unwrap();
    let large_moved_fresh = fresh.render_rgb(96, 96).unwrap();

    assert!(
        small_moved.data != small_rest.data,
        "the reshape shows at 64 px"
    );
    assert_eq!(
        small_moved.data, small_moved_fresh.data,
        "64 px after 96 px"
    );
    assert_eq!(
        large_moved.data, large_moved_fresh.data,
        "96 px after 64 px"
    );
    assert_eq!(
        large_rest_again.data, large_rest.data,
        "back to rest at 96 px"
    );
    // Every size of the face twin keeps rendering the twin too.
    twin.set_antialias_samples(0);
    let a = twin.render_rgb(64, 64).unwrap();
    let _ = twin.render_rgb(96, 96).unwrap();
    assert_eq!(twin.render_rgb(64, 64).unwrap().data, a.data);
}

/// This package's folder, read when the test runs: `cargo test` sets `CARGO_MANIFEST_DIR` for the
/// test process. The compile-time `env!` value would name whichever checkout last built the
/// test binary when several checkouts share one target dir (cargo then reuses the binary).
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(
        || std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")),
        std::path::PathBuf::from,
    )
}

/// Guards the brows' travel against a human's: an adult raises the brows by about 10 mm at full
/// AU1+AU2 (the head model's calibrated full AU, `facetwin_models::embedded::AU_PEAK_LANDMARK_MM`).
/// A 6 mm linkage moved the twin's brow landmarks 4.2 mm, and a human-trained EDM then read the
/// twin's brows as barely moving: 3 of 60 surprise, fear and anger test faces were imitated
/// recognisably (`mjcf/README.md`).
#[test]
fn full_brow_commands_move_the_brows_about_as_far_as_a_human_does() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let neutral = neutral_command();
    let rest = pose(&mut sim, &neutral);
    let peak_mm = |names: &[&str], sim: &mut FaceSim| {
        let mut a = neutral;
        for n in names {
            a[actuator_by_name(n).unwrap().index] = 1.0;
        }
        sim.reset();
        pose(sim, &neutral);
        let moved = pose(sim, &a);
        (17..=26)
            .map(|i| dist(moved[i], rest[i]) * 1e3)
            .fold(0.0, f64::max)
    };
    let raise = peak_mm(
        &[
            "brow_inner_raise_l",
            "brow_inner_raise_r",
            "brow_outer_raise_l",
            "brow_outer_raise_r",
        ],
        &mut sim,
    );
    let lower = peak_mm(&["brow_lower_l", "brow_lower_r"], &mut sim);
    eprintln!("brow landmarks at full command: raise {raise:.1} mm, lower {lower:.1} mm");
    assert!((5.0..=13.0).contains(&raise), "brow raise {raise:.1} mm");
    assert!((4.0..=13.0).contains(&lower), "brow lower {lower:.1} mm");
}
