//! The real-bus code path end to end: `facetwin emulate` serves a virtual face on a
//! pseudo-terminal, `facetwin calibrate --bus serial:PATH` calibrates it through SerialBus.

use std::process::Command;

mod common;
use common::start_emulator;

fn calibration(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("calibration written"))
        .expect("json")
}

#[test]
fn calibrate_over_the_serial_bus_against_the_kinematic_emulator() {
    let (_emu, pty) = start_emulator(&["--kinematic", "--clock", "lockstep"]);
    let out = std::env::temp_dir().join(format!("facetwin-cal-kin-{}.json", std::process::id()));
    let st = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "calibrate",
            "--bus-timeout-ms",
            "250",
            "--bus",
            &format!("serial:{pty}"),
            "--bus-clock",
            "lockstep",
            "--robot-id",
            "virtual-1",
            "--date",
            "2026-12-12",
        ])
        .args([
            "--only",
            "jaw_open,neck_yaw",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let cal = calibration(&out);
    let _ = std::fs::remove_file(&out);
    assert_eq!(cal["robot_id"], "virtual-1");
    assert!(
        cal["backend"].as_str().unwrap().contains("serial:"),
        "{}",
        cal["backend"]
    );
    let acts = cal["actuators"].as_array().unwrap();
    let jaw = acts.iter().find(|a| a["name"] == "jaw_open").unwrap();
    assert_eq!(
        (jaw["min_source"].as_str(), jaw["max_source"].as_str()),
        (Some("feedback"), Some("feedback"))
    );
    assert!(
        (jaw["max_si"].as_f64().unwrap() - 0.25).abs() < 1e-3,
        "{jaw}"
    );
    let brow = acts
        .iter()
        .find(|a| a["name"] == "brow_inner_raise_l")
        .unwrap();
    assert_eq!(brow["min_source"], "nominal", "not swept");
}

#[test]
fn calibrate_over_the_serial_bus_against_the_mujoco_twin_in_real_time() {
    let (_emu, pty) = start_emulator(&[]);
    let out = std::env::temp_dir().join(format!("facetwin-cal-twin-{}.json", std::process::id()));
    let st = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "calibrate",
            "--bus-timeout-ms",
            "250",
            "--bus",
            &format!("serial:{pty}"),
            "--only",
            "brow_inner_raise_l",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let cal = calibration(&out);
    let _ = std::fs::remove_file(&out);
    let brow = cal["actuators"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["name"] == "brow_inner_raise_l")
        .unwrap()
        .clone();
    assert_eq!(brow["max_source"], "feedback");
    assert!(
        (brow["max_si"].as_f64().unwrap() - 0.006).abs() < 1e-4,
        "{brow}"
    );
}

#[test]
fn a_bus_nobody_answers_on_is_a_clear_error() {
    let st = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "calibrate",
            "--bus",
            "serial:/dev/nonexistent-tty",
            "--out",
            "/tmp/never.json",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && text.contains("/dev/nonexistent-tty"),
        "{text}"
    );
    let st = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["calibrate", "--bus", "usb", "--out", "/tmp/never.json"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && text.contains("serial:PATH"),
        "{text}"
    );
}

#[test]
fn generate_collects_from_a_serial_bus_with_a_camera_command() {
    let (_emu, pty) = start_emulator(&["--kinematic", "--clock", "lockstep"]);
    let dir = std::env::temp_dir().join(format!("facetwin-collect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A "camera": a command that prints the same small PNG every time.
    let png_path = dir.join("frame.png");
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, 8, 6);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header()
            .unwrap()
            .write_image_data(&[90u8; 8 * 6 * 3])
            .unwrap();
    }
    std::fs::write(&png_path, &png_bytes).unwrap();
    let out = dir.join("real");
    let cam = format!("cat {}", png_path.display());
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_facetwin"))
            .args([
                "generate",
                "--samples",
                "6",
                "--shard-size",
                "3",
                "--bus-timeout-ms",
                "250",
                "--bus",
                &format!("serial:{pty}"),
                "--bus-clock",
                "lockstep",
                "--out",
            ])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&["--camera-cmd", &cam]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["dataset", "verify"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stdout));
    let samples: Vec<_> = facetwin_recordings::Dataset::open(&out)
        .unwrap()
        .samples(facetwin_recordings::StatusFilter::All)
        .map(|s| s.unwrap())
        .collect();
    assert_eq!(samples.len(), 6);
    for s in &samples {
        assert_eq!(s.status, facetwin_recordings::SampleStatus::Ok);
        assert_eq!(
            s.image, png_bytes,
            "the camera's picture is stored as it came"
        );
        assert!(
            s.landmarks_visible.iter().all(|v| !v),
            "no detector: landmarks are marked not visible"
        );
        // The steppers reached the commanded goals (within a step) before the picture.
        for (i, spec) in facetwin_mjcf::actuators::ACTUATORS.iter().enumerate() {
            let want = spec.to_si(s.command[i]);
            assert!(
                (s.positions_si[i] - want).abs() <= 1.5 * spec.si_per_step(),
                "{}: at {} want {}",
                spec.name,
                s.positions_si[i],
                want
            );
        }
    }
    // Without a camera, and with a broken one, nothing moves and the error says why.
    let _ = std::fs::remove_dir_all(&out);
    let o = run(&[]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--camera-cmd"));
    let o = run(&["--camera-cmd", "exit 3"]);
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("camera command"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.join("manifest.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
