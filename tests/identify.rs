//! `facetwin identify` end to end on a tiny variant: a twin whose one anchor pad sits 1.5 mm
//! higher and whose camera is 4 mm to the side. Identify, fitting the camera and that anchor,
//! must find both from 40 samples (tolerances: the pad within 0.5 mm of its true height, the
//! camera within 1.5 mm of its true position, a third of the error left or less), cut the
//! held-out landmark error, and resume from its checkpoint (a finished one: the same fit and
//! the report's identifiability section; a killed one: mid-run, to the same fit).

use std::path::{Path, PathBuf};
use std::process::Command;

use facetwin_mjcf::Description;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facetwin"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-identify-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const ANCHOR: &str = "lip_corner_pull_l";
const PAD_DZ_M: f64 = 0.0015;
const CAMERA_DY_M: f64 = 0.004;

fn variant() -> Description {
    let mut d = Description::embedded().with_explicit_anchors();
    let a = d.anchors.iter_mut().find(|a| a.actuator == ANCHOR).unwrap();
    a.uv_m[1] += PAD_DZ_M;
    d.camera.pos_m[1] += CAMERA_DY_M;
    d.camera.target_m[1] += CAMERA_DY_M;
    d
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().expect("runs");
    assert!(
        o.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn pad_z(d: &Description) -> f64 {
    d.all_anchors()
        .iter()
        .find(|a| a.actuator == ANCHOR)
        .unwrap()
        .uv_m[1]
}

/// `identify` fitting the camera and the one anchor, 4 iterations at most.
fn identify_cmd(data: &Path, out: &Path) -> Command {
    let mut c = bin();
    c.arg("identify")
        .arg(data)
        .args([
            "--params",
            &format!("camera,{ANCHOR}"),
            "--iterations",
            "4",
            "--workers",
            "2",
        ])
        .arg("--out")
        .arg(out);
    c
}

fn identify(data: &Path, out: &Path) -> String {
    run(&mut identify_cmd(data, out))
}

#[test]
fn identify_recovers_a_known_anchor_offset_and_camera_shift() {
    let dir = tmp("recover");
    let truth = variant();
    let vpath = dir.join("variant.toml");
    std::fs::write(&vpath, truth.to_toml().unwrap()).unwrap();
    let data = dir.join("data");
    run(bin()
        .arg("generate")
        .args([
            "--samples",
            "40",
            "--size",
            "128",
            "--seed",
            "3",
            "--shard-size",
            "20",
        ])
        .arg("--description")
        .arg(&vpath)
        .arg("--out")
        .arg(&data));
    let out = dir.join("fitted.toml");
    let printed = identify(&data, &out);
    let fitted = Description::from_file(&out).unwrap();
    let nominal = Description::embedded();
    let pad_err = (pad_z(&fitted) - pad_z(&truth)).abs();
    assert!(
        pad_err < 0.0005,
        "pad height {:.2} mm off the truth (nominal {:.2} mm off)\n{printed}",
        pad_err * 1e3,
        (pad_z(&nominal) - pad_z(&truth)).abs() * 1e3
    );
    let cam_err = (0..3)
        .map(|i| (fitted.camera.pos_m[i] - truth.camera.pos_m[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        cam_err < 0.0015,
        "camera {:.2} mm off the truth\n{printed}",
        cam_err * 1e3
    );
    // Parameters it was not asked to fit stay at the base.
    assert_eq!(fitted.silicone, nominal.silicone);
    assert_eq!(fitted.sim.jaw_kp, nominal.sim.jaw_kp);
    // The held-out samples (the test split) are scored before and after: the error falls.
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("fitted.toml.report.json")).unwrap())
            .unwrap();
    let before = report["heldout_before"]["mean_px"].as_f64().unwrap();
    let after = report["heldout_after"]["mean_px"].as_f64().unwrap();
    assert!(
        after < 0.3 * before,
        "held-out error {before:.3} -> {after:.3} px"
    );
    // Run again: the checkpoint says it is done, so it resumes with no iteration and the same bytes,
    // and the report keeps its identifiability section (the analysis is in the checkpoint).
    let first = std::fs::read(&out).unwrap();
    let report_md = dir.join("fitted.toml.report.md");
    let section = |md: &str| {
        md.find("## What the landmarks pin down")
            .map(|at| md[at..].to_string())
    };
    let first_section = section(&std::fs::read_to_string(&report_md).unwrap())
        .expect("the report has an identifiability section");
    let again = identify(&data, &out);
    assert_eq!(std::fs::read(&out).unwrap(), first, "{again}");
    assert_eq!(
        section(&std::fs::read_to_string(&report_md).unwrap()).as_deref(),
        Some(first_section.as_str()),
        "the resumed run's report lost or changed its identifiability section\n{again}"
    );
}

#[test]
fn identify_on_a_dataset_without_landmarks_says_how_to_add_them() {
    let dir = tmp("nolm");
    let data = dir.join("data");
    run(bin()
        .arg("generate")
        .args(["--samples", "4", "--size", "64", "--seed", "1"])
        .arg("--out")
        .arg(&data));
    // Every landmark moved out of the image: nothing visible, as in a real collection.
    let pts = dir.join("pts");
    std::fs::create_dir_all(&pts).unwrap();
    for i in 0..4 {
        let mut s = String::from("version: 1\nn_points: 68\n{\n");
        for _ in 0..68 {
            s.push_str("-5 -5\n");
        }
        s.push_str("}\n");
        std::fs::write(pts.join(format!("{i:06}.pts")), s).unwrap();
    }
    run(bin()
        .args(["dataset", "landmarks"])
        .arg(&data)
        .arg("--from")
        .arg(&pts));
    for args in [vec!["identify"], vec!["fit"]] {
        let mut c = bin();
        c.args(&args).arg(&data).arg("--out").arg(dir.join("x"));
        let o = c.output().unwrap();
        assert!(
            !o.status.success(),
            "{args:?} accepted a dataset without landmarks"
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("no landmarks") && err.contains("facetwin dataset landmarks"),
            "{args:?}: {err}"
        );
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{args:?}: one error line, got {err}"
        );
    }
}

#[test]
fn a_killed_identify_resumes_from_its_last_iteration_to_the_same_fit() {
    // A variant, 30 samples; identify once without a break, then again into another file,
    // killed (SIGKILL, nothing flushed) once its checkpoint holds a finished iteration and the
    // next one has begun, and started again: the fitted description is the same bytes.
    let dir = tmp("killed");
    let vpath = dir.join("variant.toml");
    std::fs::write(&vpath, variant().to_toml().unwrap()).unwrap();
    let data = dir.join("data");
    run(bin()
        .arg("generate")
        .args(["--samples", "30", "--size", "128", "--seed", "5"])
        .arg("--description")
        .arg(&vpath)
        .arg("--out")
        .arg(&data));
    let whole = dir.join("whole.toml");
    identify(&data, &whole);
    let killed = dir.join("killed.toml");
    let checkpoint = dir.join("killed.toml.identify.json");
    let mut child = identify_cmd(&data, &killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut at_kill = None;
    for _ in 0..6000 {
        let state: Option<serde_json::Value> = std::fs::read(&checkpoint)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok());
        if let Some(s) = state
            && s["iteration"].as_u64().unwrap_or(0) >= 1
            && s["done"] == false
        {
            // Into the next iteration's simulations, then kill.
            std::thread::sleep(std::time::Duration::from_millis(300));
            at_kill = Some(s["iteration"].as_u64().unwrap());
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "identify finished before it could be killed mid-run"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let at_kill = at_kill.expect("the checkpoint never recorded a finished iteration");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.exists(), "a killed run left a fitted description");
    // Started again: it says where it resumes (a restart from scratch would give the same bytes
    // too, only slower), and ends on the same fit.
    let o = identify_cmd(&data, &killed).output().unwrap();
    let printed = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{printed}");
    assert!(
        printed.contains(&format!("resuming after iteration {at_kill}")),
        "{printed}"
    );
    assert_eq!(
        std::fs::read(&killed).unwrap(),
        std::fs::read(&whole).unwrap(),
        "killed after iteration {at_kill} and resumed: {printed}"
    );
}
