//! Occlusion-aware landmark visibility: the skin between the camera and a landmark hides it (the
//! nose and brow hide the far eye of a head turned by 1 rad), while the neutral face shows every
//! landmark and the twin's own neck range (±0.6 rad) adds no occlusion beyond the facing test.

use std::path::PathBuf;

use facetwin_mjcf::actuators::{actuator_by_name, neutral_command};
use facetwin_mjcf::landmarks::{LandmarkAnchor, LandmarkSet};
use facetwin_sim::{FaceSim, HumanPose, SettleOptions};

const W: u32 = 224;
const H: u32 = 224;

fn model_path() -> PathBuf {
    manifest_dir().join("../mjcf/generated/pengrui.xml")
}

fn landmark_set() -> LandmarkSet {
    let path = model_path().with_file_name("pengrui.landmarks.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn settled(sim: &mut FaceSim) {
    let r = sim
        .settle(&SettleOptions::default())
        .expect("no divergence");
    assert!(r.settled, "did not settle: {r:?}");
}

/// The visibility rule without occlusion (what `FaceSim::landmarks` did before the ray-cast):
/// the landmark's surface faces the camera and it lies inside the image.
fn facing_only(sim: &FaceSim, set: &LandmarkSet) -> Vec<bool> {
    let verts = sim.skin_vertices();
    let faces = sim.skin_faces();
    let lm = sim.landmarks(W, H);
    let cam = sim.camera(W, H);
    set.landmarks
        .iter()
        .zip(&lm.world_m)
        .map(|(l, &p)| {
            let normal = match &l.anchor {
                LandmarkAnchor::Skin { face, .. } => {
                    let [a, b, c] = faces[*face].map(|i| verts[i]);
                    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                    [
                        e1[1] * e2[2] - e1[2] * e2[1],
                        e1[2] * e2[0] - e1[0] * e2[2],
                        e1[0] * e2[1] - e1[1] * e2[0],
                    ]
                }
                // A point on the eyeball: its outward normal runs from the eye's centre.
                LandmarkAnchor::Body { body, .. } => {
                    let c = sim.body_position(body).unwrap();
                    [p[0] - c[0], p[1] - c[1], p[2] - c[2]]
                }
            };
            cam.sees(p, normal).1
        })
        .collect()
}

fn hidden(v: &[bool]) -> Vec<usize> {
    (0..v.len()).filter(|&i| !v[i]).collect()
}

#[test]
fn neutral_face_shows_every_face_landmark_and_both_pupils() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settled(&mut sim);
    let lm = sim.landmarks(W, H);
    // All 68 face points and both pupils: the pupils' rays pass through the skin's eye openings.
    assert_eq!(hidden(&lm.visible), Vec::<usize>::new());
    assert_eq!(lm.visible.len(), 70);
}

#[test]
fn ray_cast_adds_no_false_occlusion_at_the_twins_neck_extremes() {
    // neck_yaw 0.0 / 1.0 = -0.6 / +0.6 rad, the twin's whole range. Measured: the far jaw line is
    // turned away (the facing test hides it) but the nose does not yet reach the far nostril or
    // eye corner, so the ray-cast hides nothing more. It must not hide anything by self-hits.
    let set = landmark_set();
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let yaw = actuator_by_name("neck_yaw").unwrap();
    for (cmd, far_jaw) in [(0.0, [0, 1, 2, 3, 4]), (1.0, [12, 13, 14, 15, 16])] {
        let mut a = neutral_command();
        a[yaw.index] = cmd;
        sim.set_command(&a).unwrap();
        settled(&mut sim);
        let lm = sim.landmarks(W, H);
        let facing = facing_only(&sim, &set);
        assert_eq!(lm.visible, facing, "neck_yaw {cmd}");
        assert_eq!(hidden(&lm.visible), far_jaw.to_vec(), "neck_yaw {cmd}");
    }
}

#[test]
fn head_turned_one_radian_hides_the_far_eye_corner_and_pupil_the_facing_test_calls_visible() {
    // The twin's neck stops at 0.6 rad, where nothing is occluded yet (see above). The human-face
    // scene poses the same neck joints directly (no actuator limits): with the twin's rest skin as
    // the face, the camera turned 1 rad around the fixed skull sees the nose and brow cover the
    // far eye's outer corner (45 or 36), its lower lid (46 or 41) and its pupil (69 or 68).
    let set = landmark_set();
    let mut sim = FaceSim::load_human_scene(&model_path()).unwrap();
    let rest = sim.skin_vertices();
    for (yaw_rad, far_corner, far_pupil) in [(1.0, 45, 69), (-1.0, 36, 68)] {
        let pose = HumanPose {
            neck_ypr_rad: [yaw_rad, 0.0, 0.0],
            ..HumanPose::default()
        };
        sim.set_human_face(&rest, &pose).unwrap();
        let lm = sim.landmarks(W, H);
        let facing = facing_only(&sim, &set);
        for i in [far_corner, far_pupil] {
            assert!(
                facing[i],
                "yaw {yaw_rad}: {i} faces the camera, inside the image"
            );
            assert!(!lm.visible[i], "yaw {yaw_rad}: the nose hides {i}");
        }
        // The near eye's corner stays visible.
        let near_corner = 81 - far_corner;
        assert!(
            lm.visible[near_corner],
            "yaw {yaw_rad}: {near_corner} visible"
        );
    }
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
