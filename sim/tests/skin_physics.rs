//! Regression tests of the skin's physics: what makes the twin a credible silicone face rather
//! than a model that happens to settle. Each test names the defect it guards against.
//!
//! - the skin hangs under gravity by what it weighs, not by an inflated conditioning mass;
//! - a command has one equilibrium: the face it settles to does not depend on the pose before;
//! - every skin vertex a pad holds goes where its linkage puts the pad.

use std::path::{Path, PathBuf};

use facetwin_mjcf::actuators::{ACTUATORS, FACIAL_COUNT, neutral_command};
use facetwin_sim::{FaceSim, SettleOptions};
use rand::{Rng, SeedableRng};

fn generated_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from)
        .join("../mjcf/generated")
}

fn model_path() -> PathBuf {
    generated_dir().join("pengrui.xml")
}

/// A copy of the generated model with its XML edited by `edit`, in a fresh temporary folder
/// (the landmark file and texture are copied beside it).
fn edited_model(tag: &str, edit: impl Fn(&str) -> String) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("facetwin-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(generated_dir()).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
    }
    let xml = dir.join("pengrui.xml");
    let text = std::fs::read_to_string(&xml).unwrap();
    let edited = edit(&text);
    assert_ne!(edited, text, "the edit changed nothing");
    std::fs::write(&xml, edited).unwrap();
    (dir, xml)
}

fn settle(sim: &mut FaceSim) {
    let r = sim
        .settle(&SettleOptions::default())
        .expect("no divergence");
    assert!(r.settled, "did not converge: {r:?}");
}

fn worst_vertex_distance_m(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

fn random_facial_command(rng: &mut impl Rng) -> [f64; 32] {
    let mut a = neutral_command();
    for x in a.iter_mut().take(FACIAL_COUNT) {
        *x = rng.random();
    }
    a
}

#[test]
fn skin_sags_by_its_true_weight_only() {
    let neutral_face = |xml: &Path| {
        let mut sim = FaceSim::load(xml).unwrap();
        settle(&mut sim);
        sim.skin_vertices()
    };
    let with_gravity = neutral_face(&model_path());
    let (dir, xml) = edited_model("nogravity", |t| {
        t.replace("gravity=\"0 0 -9.81\"", "gravity=\"0 0 0\"")
    });
    let without = neutral_face(&xml);
    let _ = std::fs::remove_dir_all(&dir);
    let sag = worst_vertex_distance_m(&with_gravity, &without);
    eprintln!("gravity sag: {:.3} mm at the worst vertex", sag * 1e3);
    // 3 mm silicone on soft tissue sags well under a millimetre; the x300 conditioning mass of
    // an earlier model made it hang by 18.6 mm at the worst vertex.
    assert!(
        sag <= 0.0005,
        "gravity moves the neutral face by {:.3} mm",
        sag * 1e3
    );
}

#[test]
fn settled_face_does_not_depend_on_the_pose_before() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settle(&mut sim);
    let neutral = sim.save_state();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut worst = Vec::new();
    for k in 0..50 {
        let a = random_facial_command(&mut rng);
        let before = random_facial_command(&mut rng);
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        settle(&mut sim);
        let from_neutral = sim.skin_vertices();
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&before).unwrap();
        settle(&mut sim);
        sim.set_command(&a).unwrap();
        let r = sim.settle(&SettleOptions::default()).unwrap();
        assert!(
            r.settled,
            "command {k} after another did not converge: {r:?}"
        );
        worst.push(worst_vertex_distance_m(&from_neutral, &sim.skin_vertices()));
    }
    worst.sort_by(f64::total_cmp);
    let p90 = worst[(worst.len() * 9) / 10 - 1];
    let max = worst[worst.len() - 1];
    eprintln!(
        "history over 50 commands: p90 {:.4} mm, max {:.4} mm (worst vertex)",
        p90 * 1e3,
        max * 1e3
    );
    // p90 alone let one command in fifty fold the forehead two ways (5 mm apart): the worst
    // case is guarded too.
    assert!(
        p90 <= 0.0002 && max <= 0.0005,
        "the same command lands {:.3} mm apart (p90 worst vertex; max {:.3} mm) depending on the pose before",
        p90 * 1e3,
        max * 1e3
    );
}

#[test]
fn accelerated_settle_lands_where_plain_stepping_does() {
    // Anderson mixing only changes the path to equilibrium: the face it settles to must be the
    // one plain stepping reaches, within what the tolerance allows (0.2 mm p90 at the worst
    // vertex, the history criterion).
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settle(&mut sim);
    let neutral = sim.save_state();
    let plain = SettleOptions {
        anderson_memory: 0,
        ..SettleOptions::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut worst = Vec::new();
    let (mut steps_plain, mut steps_mixed) = (0, 0);
    for k in 0..30 {
        let a = random_facial_command(&mut rng);
        let mut faces = Vec::new();
        for opts in [plain, SettleOptions::default()] {
            sim.restore_state(&neutral).unwrap();
            sim.set_command(&a).unwrap();
            let r = sim.settle(&opts).unwrap();
            assert!(r.settled, "command {k} did not converge: {r:?} ({opts:?})");
            if opts.anderson_memory == 0 {
                steps_plain += r.steps;
            } else {
                steps_mixed += r.steps;
            }
            faces.push(sim.skin_vertices());
        }
        worst.push(worst_vertex_distance_m(&faces[0], &faces[1]));
    }
    worst.sort_by(f64::total_cmp);
    let p90 = worst[(worst.len() * 9) / 10 - 1];
    eprintln!(
        "accelerated vs plain: worst vertex p90 {:.4} mm, max {:.4} mm; steps {steps_mixed} vs {steps_plain}",
        p90 * 1e3,
        worst[worst.len() - 1] * 1e3
    );
    assert!(
        p90 <= 0.0002 && worst[worst.len() - 1] <= 0.0005,
        "accelerated and plain settles differ by {:.3} mm p90, {:.3} mm max (worst vertex)",
        p90 * 1e3,
        worst[worst.len() - 1] * 1e3
    );
    // Not a speed test (that is `bench_settle`): acceleration that stopped accelerating would
    // leave the step counts equal.
    assert!(
        steps_mixed < steps_plain,
        "{steps_mixed} accelerated steps against {steps_plain} plain"
    );
}

/// The body that carries each physics vertex of the skin flex, read from the model's `<flex>`.
fn flex_vertex_bodies(xml: &str) -> Vec<String> {
    let flex = &xml[xml.find("<flex name=").expect("a <flex> in the model")..];
    let start = flex.find("body=\"").unwrap() + 6;
    let end = start + flex[start..].find('"').unwrap();
    flex[start..end]
        .split_whitespace()
        .map(str::to_string)
        .collect()
}

#[test]
fn every_pad_holds_a_patch_of_skin_as_one_body_that_its_linkage_moves() {
    let xml = std::fs::read_to_string(model_path()).unwrap();
    // The bond of pad and skin is the pad's body itself: no equality stands in for it.
    assert!(
        !xml.contains("<connect "),
        "a connect equality ties skin to a pad"
    );
    let bodies = flex_vertex_bodies(&xml);
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settle(&mut sim);
    let neutral = sim.save_state();
    for spec in ACTUATORS
        .iter()
        .take(FACIAL_COUNT)
        .filter(|a| a.name != "jaw_open")
    {
        let pad = format!("pad_{}", spec.name);
        // A pad moulded into the silicone is a patch, not a point.
        let held = bodies.iter().filter(|b| **b == pad).count();
        assert!(held >= 2, "{}: the pad holds {held} skin vertex", spec.name);
        let rest = sim.body_position(&pad).unwrap();
        let mut a = neutral_command();
        a[spec.index] = 1.0;
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        settle(&mut sim);
        let moved = worst_vertex_distance_m(&[sim.body_position(&pad).unwrap()], &[rest]);
        assert!(
            moved >= 0.002,
            "{}: its pad moved {:.2} mm at full command",
            spec.name,
            moved * 1e3
        );
    }
}

#[test]
fn a_membrane_without_soft_tissue_is_detected_as_history_dependent() {
    // The guard above must be able to fail: the same model with the soft-tissue springs and the
    // bending stiffness removed (a bare stretch-only membrane, an earlier model's physics) settles
    // the same command to different faces depending on the pose before. (Either one alone keeps
    // the face well posed with pads of today's size.)
    let (dir, xml) = edited_model("notissue", |t| {
        let start = t.find("<joint stiffness=\"").unwrap();
        let end = start + t[start..].find("armature").unwrap();
        format!("{}<joint {}", &t[..start], &t[end..])
            .replace("elastic2d=\"both\"", "elastic2d=\"stretch\"")
    });
    let mut sim = FaceSim::load(&xml).unwrap();
    let opts = SettleOptions {
        max_steps: 1500,
        ..SettleOptions::default()
    };
    let _ = sim.settle(&opts).unwrap();
    let neutral = sim.save_state();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut worst = 0.0f64;
    for _ in 0..6 {
        let a = random_facial_command(&mut rng);
        let before = random_facial_command(&mut rng);
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        let _ = sim.settle(&opts).unwrap();
        let from_neutral = sim.skin_vertices();
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&before).unwrap();
        let _ = sim.settle(&opts).unwrap();
        sim.set_command(&a).unwrap();
        let _ = sim.settle(&opts).unwrap();
        worst = worst.max(worst_vertex_distance_m(&from_neutral, &sim.skin_vertices()));
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        worst > 0.001,
        "without soft tissue the worst history difference is only {:.3} mm",
        worst * 1e3
    );
}

#[test]
fn an_idle_pad_yields_to_its_neighbour_through_its_coupler_while_its_rod_holds() {
    // The compliant coupler: with the inner brow raised hard, the idle brow lowerer's rod stays
    // where its stepper holds it, and its pad is pulled along a little by the skin between them.
    let mut sim = FaceSim::load(&model_path()).unwrap();
    settle(&mut sim);
    let rest_pad = sim.body_position("pad_brow_lower_l").unwrap();
    let rest_rod = sim.joint_position("brow_lower_l").unwrap();
    let mut a = neutral_command();
    for n in ["brow_inner_raise_l", "brow_outer_raise_l"] {
        a[ACTUATORS.iter().position(|s| s.name == n).unwrap()] = 1.0;
    }
    sim.set_command(&a).unwrap();
    settle(&mut sim);
    let pad = sim.body_position("pad_brow_lower_l").unwrap();
    let yielded = worst_vertex_distance_m(&[pad], &[rest_pad]);
    let rod = (sim.joint_position("brow_lower_l").unwrap() - rest_rod).abs();
    eprintln!(
        "idle brow_lower_l: pad moved {:.3} mm, rod {:.3} mm",
        yielded * 1e3,
        rod * 1e3
    );
    assert!(
        yielded > 0.0002,
        "the idle pad locked its skin: moved {:.4} mm",
        yielded * 1e3
    );
    assert!(
        rod < 0.5 * yielded,
        "the rod gave {:.3} mm, the pad {:.3} mm: the compliance is in the wrong place",
        rod * 1e3,
        yielded * 1e3
    );
}
