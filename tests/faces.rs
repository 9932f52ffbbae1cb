//! `facetwin faces generate`: the synthetic human-face set in the twin's scene.

use std::path::{Path, PathBuf};
use std::process::Command;

use facetwin_recordings::export::read_safetensors_header;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-faces-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn faces(out: &Path, args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["faces", "generate", "--size", "64", "--out"])
        .arg(out)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn tensor(path: &Path, name: &str) -> (Vec<u64>, Vec<u8>) {
    let (h, start) = read_safetensors_header(path).unwrap();
    let t = &h[name];
    let shape = t["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    let off = t["data_offsets"].as_array().unwrap();
    let bytes = std::fs::read(path).unwrap();
    (
        shape,
        bytes[(start + off[0].as_u64().unwrap()) as usize
            ..(start + off[1].as_u64().unwrap()) as usize]
            .to_vec(),
    )
}

#[test]
fn random_faces_carry_their_true_parameters_images_and_landmarks() {
    let (a, b) = (tmp("a"), tmp("b"));
    faces(&a, &["--samples", "6", "--seed", "4"]);
    faces(&b, &["--samples", "6", "--seed", "4"]);
    let file = a.join("faces.safetensors");
    assert_eq!(
        std::fs::read(&file).unwrap(),
        std::fs::read(b.join("faces.safetensors")).unwrap(),
        "same seed, same bytes"
    );
    assert_eq!(tensor(&file, "shape").0, vec![6, 20]);
    assert_eq!(tensor(&file, "expression").0, vec![6, 20]);
    assert_eq!(tensor(&file, "pose").0, vec![6, 6]);
    assert_eq!(tensor(&file, "landmarks_px").0, vec![6, 70, 2]);
    let (_, vis) = tensor(&file, "landmarks_visible");
    for k in 0..6 {
        let n = vis[k * 70..(k + 1) * 70]
            .iter()
            .filter(|v| **v == 1)
            .count();
        assert!(n > 40, "face {k}: only {n} landmarks visible");
    }
    let (_, off) = tensor(&file, "image_offsets");
    let off: Vec<u64> = off
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let (_, blob) = tensor(&file, "image_bytes");
    assert_eq!(off.len(), 7);
    for k in 0..6 {
        assert!(
            blob[off[k] as usize..].starts_with(b"\x89PNG"),
            "image {k} is a PNG"
        );
    }
    assert!(a.join("preview.png").exists());
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn prototypes_are_seven_classes_on_each_morphology() {
    let d = tmp("proto");
    faces(&d, &["--prototypes", "3"]);
    let file = d.join("faces.safetensors");
    let (shape, class) = tensor(&file, "class");
    assert_eq!(shape, vec![21]);
    assert_eq!(class, (0..3).flat_map(|_| 0..7u8).collect::<Vec<_>>());
    let (h, _) = read_safetensors_header(&file).unwrap();
    assert_eq!(
        h["__metadata__"]["classes"],
        "neutral,happy,sad,surprise,fear,anger,disgust"
    );
    // One morphology per group of seven: the shape is the same within it, different across.
    let (_, s) = tensor(&file, "shape");
    let row = |i: usize| &s[i * 80..(i + 1) * 80];
    assert_eq!(row(0), row(6));
    assert_ne!(row(0), row(7));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_fitted_representation_is_tighter_per_class_than_landmarks_and_beats_random() {
    let d = tmp("eval");
    faces(&d, &["--prototypes", "8"]);
    let out = d.join("eval");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["eval", "representations"])
        .arg(&d)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let lm: Vec<f64> = r["table_i"]["landmark_based"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let fit: Vec<f64> = r["table_i"]["landmark_fit"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (c, (a, b)) in lm.iter().zip(&fit).enumerate() {
        assert!(b < a, "class {c}: fit CV {b} not below landmark CV {a}");
    }
    let t2 = &r["table_ii"];
    assert!(t2["landmark_fit"]["e_mse"].as_f64().unwrap() < t2["rg"]["e_mse"].as_f64().unwrap());
    assert!(t2["landmark_fit"]["m_mse"].as_f64().unwrap() < t2["rg"]["m_mse"].as_f64().unwrap());
    assert!(out.join("tsne.png").exists() && out.join("report.md").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_folder_of_real_images_with_pts_files_imports_into_the_faces_format() {
    let src = tmp("src");
    let sub = src.join("id0001");
    std::fs::create_dir_all(&sub).unwrap();
    // Two "photographs": a PNG and a JPEG with iBUG .pts files; a third image without landmarks.
    let (w, h) = (120u32, 100u32);
    let img: Vec<u8> = (0..w * h)
        .flat_map(|i| [(i % w) as u8, (i / w) as u8, 128])
        .collect();
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header().unwrap().write_image_data(&img).unwrap();
    }
    std::fs::write(sub.join("a.png"), &png_bytes).unwrap();
    let mut jpg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpg, 90)
        .encode(&img, w as u16, h as u16, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    std::fs::write(sub.join("b.jpg"), &jpg).unwrap();
    std::fs::write(sub.join("c.png"), &png_bytes).unwrap();
    let pts: Vec<[f64; 2]> = (0..68)
        .map(|i| [40.0 + (i % 10) as f64 * 4.0, 30.0 + (i / 10) as f64 * 5.0])
        .collect();
    let text = format!(
        "version: 1\nn_points: 68\n{{\n{}\n}}\n",
        pts.iter()
            .map(|p| format!("{} {}", p[0], p[1]))
            .collect::<Vec<_>>()
            .join("\n")
    );
    std::fs::write(sub.join("a.pts"), &text).unwrap();
    std::fs::write(sub.join("b.pts"), &text).unwrap();
    let out = tmp("imported");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["faces", "import"])
        .arg(&src)
        .arg("--out")
        .arg(&out)
        .args(["--size", "64"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // c.png has no .pts: the detector is asked, finds no face in the gradient, and says so.
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 without a face skipped"));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("c.png: no .pts beside it and no face found"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let file = out.join("faces.safetensors");
    let (shape, lm) = tensor(&file, "landmarks_px");
    assert_eq!(shape, vec![2, 70, 2]);
    let lm: Vec<f32> = lm
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // The crop is centred on the landmarks: their box centre lands in the middle of the 64 px image.
    let xs: Vec<f32> = (0..68).map(|i| lm[2 * i]).collect();
    let ys: Vec<f32> = (0..68).map(|i| lm[2 * i + 1]).collect();
    let cx = (xs.iter().cloned().fold(f32::INFINITY, f32::min)
        + xs.iter().cloned().fold(f32::NEG_INFINITY, f32::max))
        / 2.0;
    let cy = (ys.iter().cloned().fold(f32::INFINITY, f32::min)
        + ys.iter().cloned().fold(f32::NEG_INFINITY, f32::max))
        / 2.0;
    assert!(
        (cx - 32.0).abs() < 0.5 && (cy - 32.0).abs() < 0.5,
        "centre {cx},{cy}"
    );
    // A malformed .pts is a clear error naming the file.
    std::fs::write(sub.join("a.pts"), "version: 1\nn_points: 68\n{\n1 2\n}\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["faces", "import"])
        .arg(&src)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("a.pts"), "{e}");
    let _ = std::fs::remove_dir_all(&src);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn train_edm_then_infer_and_evaluate_it() {
    let d = tmp("edm");
    faces(&d, &["--samples", "40"]);
    let model = d.join("model");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["train", "edm"])
        .arg(&d)
        .arg("--out")
        .arg(&model)
        .args(["--epochs", "2", "--width", "8", "--size", "32"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["history"].as_array().unwrap().len(), 2);
    assert_eq!(cfg["train"]["seed"], 0);
    assert_eq!(
        cfg["data_sha256"].as_str().unwrap().len(),
        64,
        "the data hash is saved beside the weights"
    );
    // One image out of the set, through `edm infer`.
    let preview = d.join("preview.png");
    let overlay = d.join("overlay.png");
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["edm", "infer"])
        .arg(&preview)
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&overlay)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("e (AU1,") && text.contains("p (global") && text.contains("m: "),
        "{text}"
    );
    assert!(overlay.exists());
    let protos = d.join("protos");
    faces(&protos, &["--prototypes", "2"]);
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["eval", "representations"])
        .arg(&protos)
        .arg("--out")
        .arg(d.join("eval"))
        .arg("--edm")
        .arg(&model)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("eval/report.json")).unwrap())
            .unwrap();
    assert_eq!(r["table_i"]["edm"].as_array().unwrap().len(), 7);
    assert!(r["edm_table_ii"]["e_mse"].as_f64().unwrap().is_finite());
    let _ = std::fs::remove_dir_all(&d);
}

/// Guards "nothing lost when a run is killed" for EDM training: a checkpoint after every epoch,
/// written atomically, so a SIGKILL leaves a loadable model, and `--resume` finishes the run.
#[test]
fn a_killed_edm_training_leaves_a_checkpoint_and_resumes() {
    let d = tmp("edm-kill");
    faces(&d, &["--samples", "40"]);
    let model = d.join("model");
    let train = |extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_facetwin"));
        c.args(["train", "edm"])
            .arg(&d)
            .arg("--out")
            .arg(&model)
            .args(["--width", "8", "--size", "32", "--epochs", "400"])
            .args(extra);
        c
    };
    let mut child = train(&[])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !model.join("config.json").exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint after 120 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    let _ = child.wait();
    let history = |m: &Path| -> usize {
        let cfg: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(m.join("config.json")).unwrap()).unwrap();
        cfg["history"].as_array().unwrap().len()
    };
    let done = history(&model);
    assert!((1..400).contains(&done), "killed after {done} epochs");
    // The checkpoint is a model: it infers.
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["edm", "infer"])
        .arg(d.join("preview.png"))
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(d.join("o.png"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Training into it again needs a decision.
    let o = train(&[]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--resume"));
    let o = train(&["--resume", "--lr", "0.01"]).output().unwrap();
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("another architecture, options")
    );
    // --resume runs only the epochs that are left.
    let target = (done + 2).to_string();
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["train", "edm"])
        .arg(&d)
        .arg("--out")
        .arg(&model)
        .args([
            "--width", "8", "--size", "32", "--resume", "--epochs", &target,
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("resuming after epoch {done}")));
    assert_eq!(history(&model), done + 2);
    assert!(!model.join("edm.safetensors.tmp").exists() && !model.join("config.json.tmp").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// `faces from-dataset`: a twin dataset's frames and landmarks become EDM training faces, the
/// landmarks scaled with the resize, and the EDM trains on them.
#[test]
fn a_twin_dataset_becomes_edm_training_faces() {
    let d = tmp("from-dataset");
    let ds = d.join("ds");
    let bin = || Command::new(env!("CARGO_BIN_EXE_facetwin"));
    let o = bin()
        .args(["generate", "--samples", "6", "--size", "64", "--out"])
        .arg(&ds)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = d.join("faces");
    let o = bin()
        .args(["faces", "from-dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .args(["--size", "32"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = out.join("faces.safetensors");
    let (shape, lm) = tensor(&f, "landmarks_px");
    assert_eq!(shape, vec![6, 70, 2]);
    let first = facetwin_recordings::Dataset::open(&ds)
        .unwrap()
        .samples(facetwin_recordings::StatusFilter::All)
        .next()
        .unwrap()
        .unwrap();
    let x0 = f32::from_le_bytes([lm[0], lm[1], lm[2], lm[3]]);
    assert!(
        (f64::from(x0) - first.landmarks_px[0][0] / 2.0).abs() < 1e-3,
        "landmark x {x0} vs {} / 2",
        first.landmarks_px[0][0]
    );
    let (vis_shape, vis) = tensor(&f, "landmarks_visible");
    assert_eq!(vis_shape, vec![6, 70]);
    assert_eq!(vis[68] + vis[69], 0, "the pupils are not EDM landmarks");
    let o = bin()
        .args(["train", "edm"])
        .arg(&out)
        .arg("--out")
        .arg(d.join("edm"))
        .args(["--epochs", "1", "--width", "8", "--size", "32"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Landmarks only: no truth to supervise with, a clear error.
    let o = bin()
        .args(["train", "edm"])
        .arg(&out)
        .arg("--out")
        .arg(d.join("edm-sup"))
        .args([
            "--epochs",
            "1",
            "--width",
            "8",
            "--size",
            "32",
            "--supervised",
            "1",
        ])
        .output()
        .unwrap();
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("true parameters"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // With the fit as truth: the faces-generate layout, the robot's morphology in every row.
    let fitted = d.join("fitted");
    let o = bin()
        .args(["faces", "from-dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&fitted)
        .args(["--size", "32", "--fit-truth"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = fitted.join("faces.safetensors");
    let (e_shape, _) = tensor(&f, "expression");
    let (m_shape, m) = tensor(&f, "shape");
    let (p_shape, _) = tensor(&f, "pose");
    assert_eq!(
        (e_shape, m_shape.clone(), p_shape),
        (vec![6, 20], vec![6, 20], vec![6, 6])
    );
    let row = (m_shape[1] * 4) as usize;
    assert!(
        m.chunks(row).all(|r| r == &m[..row]),
        "one robot, one morphology"
    );
    let o = bin()
        .args(["train", "edm"])
        .arg(&fitted)
        .arg("--out")
        .arg(d.join("edm-sup"))
        .args([
            "--epochs",
            "1",
            "--width",
            "8",
            "--size",
            "32",
            "--supervised",
            "1",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A dataset folder that is not one is a clear error.
    let o = bin()
        .args(["faces", "from-dataset"])
        .arg(d.join("nothing"))
        .arg("--out")
        .arg(d.join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let _ = std::fs::remove_dir_all(&d);
}
