//! The checked-in default models (`models/default/`, written by `experiment paper`): they were
//! trained on the embedded twin as it is now, or on a face measured to settle where it does (a
//! changed twin fails here until they are retrained), and `facetwin imitate --image face.png` works with them on a fresh clone.

use std::path::Path;
use std::process::Command;

fn default_dir() -> std::path::PathBuf {
    manifest_dir().join("models/default")
}

#[test]
fn default_models_were_trained_on_the_embedded_twin_or_a_measured_equivalent() {
    let twin: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(default_dir().join("twin.json"))
            .expect("models/default/twin.json"),
    )
    .expect("twin.json");
    let now = facetwin_mjcf::generate(&facetwin_mjcf::Description::embedded())
        .expect("embedded description")
        .model_hash;
    // A numerical change to the twin that keeps its physics may stand in for a retrain, but only
    // with its measurement: how far the two faces settle apart, worst vertex, under 1 mm.
    let equivalent = twin["equivalent_faces"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|e| e["model_hash"].as_str() == Some(now.as_str()));
    if let Some(e) = equivalent {
        for key in [
            "max_vertex_difference_mm_jaw_closed",
            "max_vertex_difference_mm_full_jaw",
        ] {
            let mm = e[key].as_f64().unwrap_or(f64::INFINITY);
            assert!(mm < 1.0, "{key} = {mm} mm: not an equivalent face");
        }
        assert!(e["measured_by"].as_str().is_some_and(|c| !c.is_empty()));
        return;
    }
    assert_eq!(
        twin["model_hash"].as_str(),
        Some(now.as_str()),
        "the embedded twin changed since models/default was trained: rerun \
         `facetwin experiment paper` and copy its default_models/ into models/default/"
    );
}

#[test]
fn imitate_runs_on_a_human_face_with_the_default_models() {
    let out = std::env::temp_dir().join(format!("facetwin-default-imitate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    // A human face: the head model rendered by `faces generate --prototypes 1` (happy).
    let faces = out.join("faces");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args([
            "faces",
            "generate",
            "--prototypes",
            "1",
            "--size",
            "96",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&faces)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Its second image (happy), cut out of faces.safetensors (PNG bytes at image_offsets).
    let path = faces.join("faces.safetensors");
    let (header, start) = facetwin_recordings::export::read_safetensors_header(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let range = |name: &str| {
        let o = header[name]["data_offsets"].as_array().unwrap();
        (start + o[0].as_u64().unwrap()) as usize..(start + o[1].as_u64().unwrap()) as usize
    };
    let off: Vec<u64> = bytes[range("image_offsets")]
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let blob = &bytes[range("image_bytes")];
    let png = out.join("face.png");
    std::fs::write(&png, &blob[off[1] as usize..off[2] as usize]).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["imitate", "--image"])
        .arg(&png)
        .arg("--out")
        .arg(out.join("imitated"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("imitated").join("face_imitated.png").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn imitate_frames_a_photograph_and_the_judge_reads_the_person_and_the_twin() {
    // A real photograph (a laughing person, MIT-licensed test data of the instruments): the
    // detector finds the face, the picture is framed as the EDM's training faces, and the
    // outside judge reads both the crop and the twin's imitation.
    let out = std::env::temp_dir().join(format!("facetwin-photo-imitate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let photo = manifest_dir().join("instruments/tests/data/people-3.jpg");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["imitate", "--judge", "--image"])
        .arg(&photo)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let judged: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("judged.json")).unwrap()).unwrap();
    let frame = &judged[0];
    let labels: Vec<&str> = frame["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    let p = |who: &str| -> Vec<f64> {
        frame[who]
            .as_array()
            .unwrap_or_else(|| panic!("no face found in the {who}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    // The crop still shows the person laughing: framing kept the face whole.
    let input = p("input");
    let happy = labels.iter().position(|&l| l == "happy").unwrap();
    assert!(input[happy] > 0.5, "the crop reads {input:?}");
    assert_eq!(p("twin").len(), 7);
    // The picture beside the twin is the crop at the EDM's input size: the two halves are equal.
    let png = std::fs::read(out.join("people-3_imitated.png")).unwrap();
    let info = png::Decoder::new(std::io::Cursor::new(png))
        .read_info()
        .unwrap();
    let (w, h) = (info.info().width, info.info().height);
    assert_eq!(w, 2 * h, "{w}×{h}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_default_models_are_found_at_run_time_through_the_environment() {
    // FACETWIN_MODELS comes first: set to a folder without the models it is an error that names
    // it (no silent fallback to the source tree); set to a copy of models/default it is used.
    let out = std::env::temp_dir().join(format!("facetwin-models-env-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(out.join("empty")).unwrap();
    let photo = manifest_dir().join("instruments/tests/data/people-1.jpg");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .env("FACETWIN_MODELS", out.join("empty"))
        .args(["imitate", "--image"])
        .arg(&photo)
        .arg("--out")
        .arg(out.join("a"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("FACETWIN_MODELS"),
        "{err}"
    );
    assert!(!out.join("a").exists());
    let copy = out.join("copy");
    for sub in ["edm", "etm", "etm_inv"] {
        copy_dir(&default_dir().join(sub), &copy.join(sub));
    }
    // The ETM names its ETM-INV by a relative path, which the copy keeps.
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .env("FACETWIN_MODELS", &copy)
        .args(["imitate", "--image"])
        .arg(&photo)
        .arg("--out")
        .arg(out.join("b"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("b").join("people-1_imitated.png").exists());
    let _ = std::fs::remove_dir_all(&out);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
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
