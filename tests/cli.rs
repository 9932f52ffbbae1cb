//! End-to-end checks of the `facetwin` binary: bad input is one clear line and a non-zero exit.

use std::process::Command;

fn facetwin(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout),
    )
}

#[test]
fn unknown_actuator_is_a_clear_error() {
    let (ok, text) = facetwin(&[
        "pose",
        "--set",
        "brow_wiggle=0.5",
        "--out",
        "/tmp/never.png",
    ]);
    assert!(!ok);
    assert!(text.contains("unknown actuator `brow_wiggle`"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
}

#[test]
fn out_of_range_and_nan_values_are_rejected() {
    for v in ["1.5", "NaN", "-0.1"] {
        let (ok, text) = facetwin(&[
            "pose",
            "--set",
            &format!("jaw_open={v}"),
            "--out",
            "/tmp/never.png",
        ]);
        assert!(!ok && text.contains("jaw_open"), "{v}: {text}");
    }
}

#[test]
fn missing_model_file_names_the_path() {
    let (ok, text) = facetwin(&["model", "check", "--model", "/nonexistent/pengrui.xml"]);
    assert!(!ok && text.contains("/nonexistent/pengrui.xml"), "{text}");
}

#[test]
fn malformed_description_names_the_file() {
    let path = std::env::temp_dir().join(format!("facetwin-bad-{}.toml", std::process::id()));
    std::fs::write(&path, "robot_id = [").unwrap();
    let (ok, text) = facetwin(&[
        "model",
        "build",
        "--description",
        path.to_str().unwrap(),
        "--out",
        "/tmp/facetwin-never",
    ]);
    let _ = std::fs::remove_file(&path);
    assert!(!ok && text.contains("malformed description"), "{text}");
}

#[test]
fn pose_writes_a_png() {
    let out = std::env::temp_dir().join(format!("facetwin-pose-{}.png", std::process::id()));
    let (ok, text) = facetwin(&[
        "pose",
        "--preset",
        "smile",
        "--size",
        "64",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    let bytes = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    assert_eq!(&bytes[1..4], b"PNG");
}
