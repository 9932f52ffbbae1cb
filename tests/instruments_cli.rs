//! `facetwin detect`, `facetwin judge` and `dataset landmarks --detect` as a user runs them: real
//! photographs in (instruments/tests/data, MIT, from `@vladmandic/face-api`), `.pts` files and readings
//! out, and one clear line for a picture without a face.

use std::path::PathBuf;
use std::process::Command;

use facetwin_recordings::{Dataset, StatusFilter};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facetwin"))
}

fn photo(name: &str) -> PathBuf {
    manifest_dir().join("instruments/tests/data").join(name)
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-instr-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `facetwin dataset landmarks DIR --detect`, which must succeed.
fn detect_landmarks(data: &std::path::Path) -> std::process::Output {
    let o = bin()
        .args(["dataset", "landmarks"])
        .arg(data)
        .arg("--detect")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

/// Every sample of a dataset, in order.
fn samples_of(data: &std::path::Path) -> Vec<facetwin_recordings::Sample> {
    Dataset::open(data)
        .unwrap()
        .samples(StatusFilter::All)
        .map(|s| s.unwrap())
        .collect()
}

/// A PNG of a colour gradient: no face in it.
fn faceless_png(path: &std::path::Path) {
    let (w, h) = (160u32, 120u32);
    let img: Vec<u8> = (0..w * h)
        .flat_map(|i| [(i % w) as u8, (i / w) as u8, 90])
        .collect();
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header().unwrap().write_image_data(&img).unwrap();
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn judge_reads_three_smiling_people_as_happy() {
    let o = bin()
        .arg("judge")
        .arg(photo("people-3.jpg"))
        .args(["--json", "--shift-px", "8"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let faces = v.as_array().unwrap();
    assert_eq!(faces.len(), 3, "{v}");
    for f in faces {
        assert_eq!(f["top"], "happy", "{f}");
        let sum: f64 = f["probabilities"]
            .as_object()
            .unwrap()
            .values()
            .map(|p| p.as_f64().unwrap())
            .sum();
        assert!((sum - 1.0).abs() < 1e-3);
    }
}

#[test]
fn detect_writes_68_points_that_read_back() {
    let out = tmp("detect");
    let o = bin()
        .arg("detect")
        .arg(photo("people-3.jpg"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("3 face(s)"));
    let text = std::fs::read_to_string(out.join("people-3.pts")).unwrap();
    let pts = facetwin_instruments::pts::parse(&text, &out.join("people-3.pts")).unwrap();
    assert_eq!(pts.len(), 68);
    assert!(
        pts.iter()
            .all(|p| p[0] > 0.0 && p[0] < 1920.0 && p[1] > 0.0 && p[1] < 1350.0)
    );
}

#[test]
fn a_picture_without_a_face_is_one_clear_error_and_writes_nothing() {
    let dir = tmp("noface");
    let pic = dir.join("wall.png");
    faceless_png(&pic);
    for cmd in ["detect", "judge"] {
        let o = bin().arg(cmd).arg(&pic).output().unwrap();
        assert!(!o.status.success(), "{cmd}");
        assert_ne!(o.status.code(), Some(101), "{cmd} panicked");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("wall.png: no face found"), "{cmd}: {err}");
        assert!(
            err.contains("no face found in 1 of 1 pictures"),
            "{cmd}: {err}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("backtrace"),
            "{err}"
        );
    }
    assert!(!dir.join("wall.pts").exists());
}

#[test]
fn dataset_landmarks_detect_attaches_the_detectors_points_to_twin_frames() {
    let dir = tmp("dsdetect");
    let data = dir.join("data");
    let o = bin()
        .args([
            "generate",
            "--samples",
            "3",
            // The robot camera's 448 px: at 224 px dlib puts the mouth on the nose in 2 of these 3
            // open-mouth frames (docs/face-mechanism.md, "Known defects").
            "--size",
            "448",
            "--seed",
            "4",
            "--vary",
            "jaw_open",
        ])
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let exact = samples_of(&data);
    let o = detect_landmarks(&data);
    assert!(String::from_utf8_lossy(&o.stdout).contains("found a face in 3 of 3 frames"));
    let detected = samples_of(&data);
    for (a, b) in exact.iter().zip(&detected) {
        assert_ne!(
            a.landmarks_px[..68],
            b.landmarks_px[..68],
            "the detector's points replace the twin's"
        );
        // The detector's landmarks lie near the twin's own (the label gap is pixels, not the face).
        let mean_px: f64 = (0..68)
            .map(|i| {
                ((a.landmarks_px[i][0] - b.landmarks_px[i][0]).powi(2)
                    + (a.landmarks_px[i][1] - b.landmarks_px[i][1]).powi(2))
                .sqrt()
            })
            .sum::<f64>()
            / 68.0;
        assert!(
            mean_px < 15.0,
            "sample {}: {mean_px:.1} px from the twin's landmarks",
            a.index
        );
        assert!(b.landmarks_visible[..68].iter().all(|&v| v));
    }
}

/// Below 256 px `dataset landmarks --detect` must read a frame as `identify --landmarks detector`
/// and the collected labels' neutral do (`detector_space::open_for`, which doubles the frame
/// first): a real robot's labels and the neutral they are measured from then come from one
/// detector. Reading the labels with another upsampling would put a resolution gap into every label.
#[test]
fn dataset_landmarks_detect_reads_small_frames_as_identify_does() {
    use facetwin_collect::identify::detector_space;
    let dir = tmp("dsdetect-small");
    let data = dir.join("data");
    let o = bin()
        .args(["generate", "--samples", "2", "--size", "192", "--seed", "5"])
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    detect_landmarks(&data);
    let det = detector_space::open_for(192).unwrap();
    let samples = samples_of(&data);
    assert_eq!(samples.len(), 2);
    for s in &samples {
        let img = facetwin_recordings::image_decode::decode_rgb(&s.image).unwrap();
        let expected = detector_space::detect(&det, img.width_px, img.height_px, &img.data)
            .unwrap()
            .expect("identify's detector finds the face");
        for (i, (got, want)) in s.landmarks_px[..68].iter().zip(&expected).enumerate() {
            assert!(
                (got[0] - want[0]).abs() < 1e-3 && (got[1] - want[1]).abs() < 1e-3,
                "sample {} point {i}: attached {got:?}, identify's detector {want:?}",
                s.index
            );
        }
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
