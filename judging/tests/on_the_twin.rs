//! The evaluations on the default face: the detector sees it, the floor is small, what must be
//! perceived is, and the same twin gives the same report bytes.

use facetwin_instruments::{Detector, Judge};
use facetwin_judging::expressions::{self, ExpressionOptions};
use facetwin_judging::perceived::{self, PerceivedOptions};
use facetwin_sim::FaceSim;

fn sim() -> FaceSim {
    let xml = manifest_dir().join("../mjcf/generated/pengrui.xml");
    FaceSim::load(&xml).unwrap()
}

#[test]
fn perceived_reads_every_facial_actuator_against_a_small_floor() {
    let det = Detector::open_default().expect("scripts/setup installs dlib's shape predictor");
    let mut s = sim();
    let opts = PerceivedOptions::default();
    let (r, looks) = perceived::evaluate(&mut s, &det, &opts, |_| {}).unwrap();
    assert_eq!(r.facial, 23);
    assert_eq!(r.actuators.len(), 23);
    assert_eq!(looks.actuators.len(), 23);
    // The neutral face's eyes are a plausible distance apart in a 448 px render.
    assert!(r.iod_px > 60.0 && r.iod_px < 300.0, "IOD {} px", r.iod_px);
    // Small gaze and lid changes move the detector's landmarks a little, not by a brow's rise.
    for f in &r.floor_changes {
        assert!(
            f.largest_motion_iod < 0.05,
            "{}: {}",
            f.change,
            f.largest_motion_iod
        );
    }
    // Opening the jaw is visible to anyone.
    let jaw = r
        .actuators
        .iter()
        .find(|a| a.actuator == "jaw_open")
        .unwrap();
    assert!(jaw.perceived && jaw.ratio > 4.0, "{jaw:?}");
    assert!(jaw.skin_in_plane_mm > 5.0, "{jaw:?}");
    assert_eq!(
        r.perceived,
        r.actuators.iter().filter(|a| a.perceived).count()
    );
    // Same twin, same command history, same report.
    let (again, _) = perceived::evaluate(&mut s, &det, &opts, |_| {}).unwrap();
    assert_eq!(
        serde_json::to_string(&r).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
}

#[test]
fn expressions_reads_each_preset_and_keeps_the_sweeps_best() {
    let det = Detector::open_default().unwrap();
    let judge = Judge::embedded().unwrap();
    let mut s = sim();
    let opts = ExpressionOptions {
        sweep: 4,
        ..ExpressionOptions::default()
    };
    let (r, looks) = expressions::evaluate(&mut s, &det, &judge, &opts, |_| {}).unwrap();
    assert_eq!(r.presets.len(), facetwin_mjcf::presets::PRESET_NAMES.len());
    assert_eq!(looks.presets.len(), r.presets.len());
    for p in &r.presets {
        assert!(p.face_found, "{}: no face", p.name);
        let sum: f32 = p.probabilities.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4, "{}: {sum}", p.name);
    }
    let neutral = &r.presets[0];
    assert_eq!(neutral.name, "neutral");
    assert_eq!(neutral.expected.as_deref(), Some("neutral"));
    // Every class has a best, from one of the 4 sweep commands, each of which has 1-8 active actuators.
    assert_eq!(r.best.len() + r.sweep_without_face.min(1) * 7, 7);
    for b in &r.best {
        assert!(b.sample < 4);
        assert!(!b.command.is_empty() && b.command.len() <= 8, "{b:?}");
    }
}

#[test]
fn the_sweep_is_the_seeds() {
    let a = expressions::sweep_commands(&ExpressionOptions {
        sweep: 20,
        ..Default::default()
    });
    let b = expressions::sweep_commands(&ExpressionOptions {
        sweep: 20,
        ..Default::default()
    });
    let c = expressions::sweep_commands(&ExpressionOptions {
        sweep: 20,
        seed: 1,
        ..Default::default()
    });
    assert_eq!(a, b);
    assert_ne!(a, c);
    let neutral = facetwin_mjcf::actuators::neutral_command();
    for cmd in &a {
        let active = (0..23).filter(|&i| cmd[i] != neutral[i]).count();
        assert!((1..=8).contains(&active));
        assert_eq!(&cmd[23..], &neutral[23..], "eyes and neck stay at neutral");
    }
}

#[test]
fn bad_options_are_refused_with_their_values() {
    let det = Detector::open_default().unwrap();
    let mut s = sim();
    let opts = PerceivedOptions {
        threshold: 0.0,
        ..Default::default()
    };
    let e = perceived::evaluate(&mut s, &det, &opts, |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("positive") && e.contains('0'), "{e}");
}

#[test]
fn the_judge_finds_and_reads_the_twin_in_a_96_px_picture() {
    // `eval imitation` shows the judge 96 px pictures (the prototype faces' size). The detector
    // finds the face there, and a smile's top class is the one a 448 px render gets.
    let fj = facetwin_judging::faces::FaceJudge::open_default().unwrap();
    let mut s = sim();
    let cmd = facetwin_mjcf::presets::preset("happy").unwrap();
    s.reset();
    s.set_command(&cmd).unwrap();
    assert!(s.settle(&Default::default()).unwrap().settled);
    let small = s.render_rgb(96, 96).unwrap();
    let large = s.render_rgb(448, 448).unwrap();
    let p_small = fj
        .read(96, 96, &small.data)
        .unwrap()
        .expect("face found at 96 px");
    let p_large = fj.read(448, 448, &large.data).unwrap().expect("face found");
    let top = facetwin_judging::faces::top_class;
    assert_eq!(facetwin_instruments::EXPRESSIONS[top(&p_large)], "happy");
    assert!(p_small[3] > 0.3, "happy at 96 px: {p_small:?}");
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
