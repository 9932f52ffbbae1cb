//! `facetwin dataset export --format lerobot`: the LeRobot v3.0 layout, the same bytes for the same
//! dataset, one episode per shard, and — with the real `lerobot` package (`scripts/test` installs it into
//! `.cache/` and sets `FACETWIN_LEROBOT_PYTHON`) — frames read by `LeRobotDataset` equal to the MCAP
//! shards' values. Without that Python the reader check says it was skipped.

use std::path::{Path, PathBuf};
use std::process::Command;

use facetwin_recordings::{Dataset, StatusFilter};
use serde_json::{Value, json};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facetwin"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-lerobot-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().expect("runs");
    assert!(
        o.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn generate(out: &Path, samples: &str, extra: &[&str]) {
    run(bin()
        .args([
            "generate",
            "--samples",
            samples,
            "--shard-size",
            "50",
            "--size",
            "64",
            "--seed",
            "3",
        ])
        .arg("--out")
        .arg(out)
        .args(extra));
}

fn export(dir: &Path, out: &Path, extra: &[&str]) {
    run(bin()
        .args(["dataset", "export"])
        .arg(dir)
        .args(["--format", "lerobot", "--out"])
        .arg(out)
        .args(extra));
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn rgb_sum(png_bytes: &[u8]) -> u64 {
    let mut dec = png::Decoder::new(std::io::Cursor::new(png_bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type.samples(), 3, "the twin writes RGB PNGs");
    buf[..(info.width * info.height * 3) as usize]
        .iter()
        .map(|&v| u64::from(v))
        .sum()
}

/// A 100-sample dataset (two shards) exported twice: the same bytes, the v3.0 layout, two episodes, and
/// with the real reader every checked frame equal to the MCAP shards.
#[test]
fn a_100_sample_export_loads_in_lerobot_with_the_shards_values() {
    let d = tmp("uniform");
    let ds_dir = d.join("ds");
    generate(&ds_dir, "100", &[]);
    let (a, b) = (d.join("a"), d.join("b"));
    export(&ds_dir, &a, &["--status", "all"]);
    export(&ds_dir, &b, &["--status", "all"]);
    let fa = files(&a);
    let names: Vec<&str> = fa.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "data/chunk-000/file-000.parquet",
            "meta/episodes/chunk-000/file-000.parquet",
            "meta/info.json",
            "meta/stats.json",
            "meta/tasks.parquet"
        ]
    );
    assert!(
        fa == files(&b),
        "the same dataset exports to the same bytes"
    );
    let info: Value =
        serde_json::from_slice(&std::fs::read(a.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], 100);
    assert_eq!(info["total_episodes"], 2, "one episode per shard of 50");
    assert_eq!(info["features"]["action"]["shape"], json!([32]));
    assert_eq!(info["features"]["observation.state"]["shape"], json!([32]));
    assert_eq!(
        info["features"]["observation.images.face"]["dtype"],
        "image"
    );
    assert_eq!(
        info["features"]["observation.images.face"]["shape"],
        json!([64, 64, 3])
    );
    assert_eq!(info["splits"]["train"], "0:2");

    // Export again over the first: replaced in place, and a path that is not an export is refused.
    export(&ds_dir, &a, &["--status", "all"]);
    let not_export = d.join("not-an-export");
    std::fs::create_dir_all(&not_export).unwrap();
    let o = bin()
        .args(["dataset", "export"])
        .arg(&ds_dir)
        .args(["--format", "lerobot", "--out"])
        .arg(&not_export)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("is not a LeRobot export"), "{err}");

    // The values the reader must return, from the MCAP shards.
    let samples: Vec<_> = Dataset::open(&ds_dir)
        .unwrap()
        .samples(StatusFilter::All)
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(samples.len(), 100);
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let checked: Vec<Value> = [0usize, 1, 49, 50, 77, 99]
        .iter()
        .map(|&i| {
            let s = &samples[i];
            json!({
                "frame": i,
                "sample_index": s.index,
                "action": f32s(&s.command),
                "state": f32s(&s.positions_si),
                "landmarks_px": s.landmarks_px.iter().map(|p| [p[0] as f32, p[1] as f32]).collect::<Vec<_>>(),
                "visible": s.landmarks_visible,
                "status": s.status.code(),
                "image_rgb_sum": rgb_sum(&s.image),
            })
        })
        .collect();
    let expected = json!({"frames": 100, "episodes": 2, "fps": 10.0, "width": 64, "height": 64, "samples": checked});
    let expected_path = d.join("expected.json");
    std::fs::write(&expected_path, expected.to_string()).unwrap();

    let Some(python) = std::env::var_os("FACETWIN_LEROBOT_PYTHON") else {
        eprintln!(
            "SKIPPED the LeRobotDataset check: FACETWIN_LEROBOT_PYTHON not set (scripts/test installs lerobot)"
        );
        let _ = std::fs::remove_dir_all(&d);
        return;
    };
    let script = manifest_dir().join("tests/python/check_lerobot.py");
    let o = Command::new(python)
        .arg(script)
        .arg(&a)
        .arg(&expected_path)
        .env("HF_HUB_OFFLINE", "1")
        .env("HF_DATASETS_OFFLINE", "1")
        .env("HF_HOME", d.join("hf"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "LeRobotDataset check failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
    let _ = std::fs::remove_dir_all(&d);
}

/// A trajectory dataset: episodes are its shards (each one continuous trajectory from the neutral face),
/// `fps` is 1 / trajectory_dt_secs and timestamps are frame / fps.
#[test]
fn trajectory_export_has_the_trajectory_rate() {
    let d = tmp("trajectory");
    let ds_dir = d.join("ds");
    generate(
        &ds_dir,
        "60",
        &["--strategy", "trajectory", "--trajectory-dt-secs", "0.05"],
    );
    let out = d.join("lr");
    export(&ds_dir, &out, &["--status", "all"]);
    let info: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["fps"], 20);
    assert_eq!(info["total_episodes"], 2, "60 samples in shards of 50");
    assert_eq!(info["total_frames"], 60);
    let stats: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/stats.json")).unwrap()).unwrap();
    // Frames 0..49 and 0..9: the largest timestamp is frame 49 at 20 fps.
    let ts_max = stats["timestamp"]["max"][0].as_f64().unwrap();
    assert!((ts_max - 49.0 / 20.0).abs() < 1e-6, "{ts_max}");
    assert_eq!(
        stats["observation.images.face"]["mean"]
            .as_array()
            .unwrap()
            .len(),
        3,
        "per channel"
    );
    let _ = std::fs::remove_dir_all(&d);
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
