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
        (brow["max_si"].as_f64().unwrap()
            - facetwin_mjcf::actuators::actuator_by_name("brow_inner_raise_l")
                .unwrap()
                .max_si)
            .abs()
            < 1e-4,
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

/// A camera for the collection tests: a command printing the same small PNG.
fn test_camera(dir: &std::path::Path) -> String {
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, 8, 6);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header()
            .unwrap()
            .write_image_data(&[90u8; 8 * 6 * 3])
            .unwrap();
    }
    let p = dir.join("frame.png");
    std::fs::write(&p, &png_bytes).unwrap();
    format!("cat {}", p.display())
}

/// Replies before an injected fault starts: the opening of the bus and the first sample's move.
const FAULT_AFTER: &str = "1500";

/// `facetwin generate` over the serial bus against `facetwin emulate --kinematic --clock lockstep`
/// with `faults`; returns the output and every stored sample.
fn collect_with_fault(
    tag: &str,
    clock: &str,
    faults: &[&str],
) -> (
    std::process::Output,
    Vec<facetwin_recordings::Sample>,
    common::Killed,
) {
    let mut args = vec![
        "--kinematic",
        "--clock",
        clock,
        "--fault-after-replies",
        FAULT_AFTER,
    ];
    args.extend_from_slice(faults);
    let (emu, pty) = start_emulator(&args);
    let dir = std::env::temp_dir().join(format!("facetwin-fault-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("real");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["generate", "--samples", "6", "--shard-size", "1"])
        .args(["--bus-timeout-ms", "250", "--bus", &format!("serial:{pty}")])
        .args([
            "--bus-clock",
            if clock == "wall" {
                "device"
            } else {
                "lockstep"
            },
        ])
        .args(["--camera-cmd", &test_camera(&dir), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let samples = match facetwin_recordings::Dataset::open(&out) {
        Ok(ds) => ds
            .samples(facetwin_recordings::StatusFilter::All)
            .map(|s| s.unwrap())
            .collect(),
        Err(_) => vec![],
    };
    let _ = std::fs::remove_dir_all(&dir);
    (o, samples, emu)
}

/// What the user relies on after any fault: a sample stored as `ok` shows its command (every
/// actuator on its commanded goal).
fn assert_ok_samples_are_on_their_commands(samples: &[facetwin_recordings::Sample]) {
    for s in samples
        .iter()
        .filter(|s| s.status == facetwin_recordings::SampleStatus::Ok)
    {
        for (i, spec) in facetwin_mjcf::actuators::ACTUATORS.iter().enumerate() {
            let want = spec.to_si(s.command[i]);
            assert!(
                (s.positions_si[i] - want).abs() <= 1.5 * spec.si_per_step(),
                "sample {} stored as ok with {} at {} (commanded {want})",
                s.index,
                spec.name,
                s.positions_si[i]
            );
        }
    }
}

/// The collection stops at a latched emergency stop, says why, and stores nothing of the
/// interrupted sample; the robot is then left to the safe state (hold, then the device watchdog).
fn assert_stopped_with(
    o: &std::process::Output,
    samples: &[facetwin_recordings::Sample],
    want: &[&str],
) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "collection went on: {err}");
    assert!(err.contains("emergency stop"), "{err}");
    for w in want {
        assert!(err.contains(w), "expected {w:?} in: {err}");
    }
    assert!(samples.len() < 6, "all samples stored despite the fault");
    assert_ok_samples_are_on_their_commands(samples);
}

#[test]
fn fault_link_dropped_mid_move_stops_the_collection() {
    let (o, samples, _emu) = collect_with_fault("drop", "lockstep", &["--fault-drop-link"]);
    assert_stopped_with(&o, &samples, &["is gone"]);
}

#[test]
fn fault_garbage_on_the_line_latches_the_emergency_stop_and_the_robot_stops() {
    // Real time, so that the devices' clock runs on after the host has gone.
    let (o, samples, emu) = collect_with_fault("garbage", "wall", &["--fault-garbage"]);
    assert_stopped_with(&o, &samples, &["3 failed bus cycles in a row"]);
    // The host has exited: its devices stop by their bus watchdog and are at rest.
    assert!(
        emu.wait_for_line("all nodes at rest", std::time::Duration::from_secs(3))
            .is_some(),
        "the robot did not reach rest after the emergency stop"
    );
}

#[test]
fn fault_alert_bit_latches_the_emergency_stop() {
    let (o, samples, _emu) = collect_with_fault("alert", "lockstep", &["--fault-alert", "12"]);
    assert_stopped_with(&o, &samples, &["id 12", "hardware error"]);
}

#[test]
fn fault_node_that_stops_answering_latches_the_emergency_stop() {
    let (o, samples, _emu) = collect_with_fault("silent", "lockstep", &["--fault-silent", "20"]);
    assert_stopped_with(&o, &samples, &["id 20", "did not answer"]);
}

#[test]
fn fault_stalled_node_gives_safety_samples_never_ok() {
    // jaw_open (id 22) jams mid-collection; the bus keeps working, so the collection finishes.
    let (o, samples, _emu) = collect_with_fault("stall", "lockstep", &["--fault-stall", "22"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(samples.len(), 6);
    assert_ok_samples_are_on_their_commands(&samples);
    let safety: Vec<_> = samples
        .iter()
        .filter(|s| s.status == facetwin_recordings::SampleStatus::Safety)
        .collect();
    assert!(!safety.is_empty(), "no sample marked safety");
    for s in &safety {
        assert!(
            s.safety_events
                .iter()
                .any(|e| e.contains("stall") && e.contains("jaw_open")),
            "{:?}",
            s.safety_events
        );
    }
}

/// `kill -9` of the process driving the robot: nobody sends anything any more; the emulated
/// devices (real time) stop their motors within the Bus Watchdog time (500 ms by default).
#[test]
fn kill_9_of_the_host_leaves_the_motors_stopped_within_the_bus_watchdog_time() {
    let (emu, pty) = start_emulator(&["--kinematic"]);
    let mut host = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "calibrate",
            "--bus-timeout-ms",
            "250",
            "--bus",
            &format!("serial:{pty}"),
        ])
        .args(["--out", "/tmp/facetwin-never-written.json"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500)); // mid-sweep
    assert!(
        host.try_wait().unwrap().is_none(),
        "calibration ended before the kill"
    );
    host.kill().unwrap(); // SIGKILL: no Drop, no stop, nothing more on the wire
    let killed = std::time::Instant::now();
    let _ = host.wait();
    let (first, _) = emu
        .wait_for_line("bus watchdog: id", std::time::Duration::from_secs(3))
        .expect("the devices' bus watchdog never fired");
    let (_, at_rest) = emu
        .wait_for_line("all nodes at rest", std::time::Duration::from_secs(3))
        .expect("motors still moving after the watchdog");
    let secs = (at_rest - killed).as_secs_f64();
    eprintln!("kill -9: motors stopped {secs:.3} s after the kill ({first})");
    // 0.5 s watchdog + braking at sweep speed + the emulator's 10 ms serve period + printing.
    assert!(secs < 0.5 + 0.25, "stopped {secs:.3} s after the kill");
}
