//! Every subcommand given missing, empty, malformed and out-of-range arguments and files: each must
//! refuse with a non-zero exit code and one line on stderr, never a panic (exit code 101) or a
//! backtrace, and must leave nothing where its output would have gone.

use std::path::{Path, PathBuf};
use std::process::Command;

struct Scratch {
    dir: PathBuf,
}

impl Scratch {
    fn new() -> Self {
        let dir = std::env::temp_dir().join(format!("facetwin-bad-input-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("empty_dir")).unwrap();
        std::fs::write(dir.join("empty.toml"), "").unwrap();
        std::fs::write(dir.join("garbage.toml"), "this is [not toml = =").unwrap();
        std::fs::write(dir.join("empty.png"), "").unwrap();
        std::fs::write(dir.join("garbage.png"), b"\x89PNG not really").unwrap();
        std::fs::write(dir.join("garbage.json"), "{ not json").unwrap();
        std::fs::write(dir.join("model.xml"), "<mujoco><worldbody>").unwrap();
        // A real picture with no face in it: flat grey.
        let mut blank = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut blank, 64, 64);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[128u8; 64 * 64 * 3]).unwrap();
        }
        std::fs::write(dir.join("blank.png"), blank).unwrap();
        Self { dir }
    }

    fn path(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Runs one bad command line and checks how it fails. `out` is where it would have written.
fn refuses(args: &[String], out: Option<&Path>) -> Result<(), String> {
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .map_err(|e| format!("could not run: {e}"))?;
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    let code = o.status.code();
    let mut problems = Vec::new();
    if o.status.success() {
        problems.push("exited 0".to_string());
    }
    if code == Some(101) || stderr.contains("panicked") {
        problems.push("panicked".to_string());
    }
    if stderr.contains("stack backtrace") || stderr.contains("RUST_BACKTRACE") {
        problems.push("printed a backtrace".to_string());
    }
    // Progress lines of work begun before the input was read are allowed before the error line;
    // the error itself is the last line and the only one saying `error`.
    let errors = lines.iter().filter(|l| l.contains("error")).count();
    if lines.last().is_none_or(|l| !l.starts_with("error: ")) || errors != 1 {
        problems.push(format!("stderr is not one error line: {lines:?}"));
    }
    if let Some(out) = out
        && out.exists()
    {
        problems.push(format!("wrote {}", out.display()));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "`facetwin {}`: {}",
            args.join(" "),
            problems.join("; ")
        ))
    }
}

#[test]
fn every_subcommand_refuses_bad_input_with_one_line_and_writes_nothing() {
    let s = Scratch::new();
    let missing = s.path("missing");
    let out = |name: &str| s.dir.join("out").join(name);
    let o = |name: &str| out(name).display().to_string();
    let cases: Vec<(Vec<String>, Option<PathBuf>)> = vec![
        (vec![], None),
        (vec!["nonsense".into()], None),
        (vec!["dataset".into()], None),
        (vec!["bench".into(), "--commands".into(), "0".into()], None),
        (vec!["bench".into(), "--commands".into(), "-3".into()], None),
        (
            vec!["bench".into(), "--model".into(), s.path("model.xml")],
            None,
        ),
        (
            vec![
                "pose".into(),
                "--preset".into(),
                "smirk".into(),
                "--out".into(),
                o("p.png"),
            ],
            Some(out("p.png")),
        ),
        (
            vec![
                "pose".into(),
                "--set".into(),
                "jaw_open=2".into(),
                "--out".into(),
                o("p.png"),
            ],
            Some(out("p.png")),
        ),
        (
            vec![
                "pose".into(),
                "--set".into(),
                "nosuch=0.5".into(),
                "--out".into(),
                o("p.png"),
            ],
            Some(out("p.png")),
        ),
        (
            vec![
                "pose".into(),
                "--set".into(),
                "jaw_open".into(),
                "--out".into(),
                o("p.png"),
            ],
            Some(out("p.png")),
        ),
        (
            vec![
                "pose".into(),
                "--size".into(),
                "0".into(),
                "--out".into(),
                o("p.png"),
            ],
            Some(out("p.png")),
        ),
        (
            vec![
                "sheet".into(),
                "--model".into(),
                missing.clone(),
                "--out".into(),
                o("s.png"),
            ],
            Some(out("s.png")),
        ),
        (
            vec![
                "model".into(),
                "build".into(),
                "--description".into(),
                missing.clone(),
                "--out".into(),
                o("m"),
            ],
            Some(out("m")),
        ),
        (
            vec![
                "model".into(),
                "build".into(),
                "--description".into(),
                s.path("empty.toml"),
                "--out".into(),
                o("m"),
            ],
            Some(out("m")),
        ),
        (
            vec![
                "model".into(),
                "build".into(),
                "--description".into(),
                s.path("garbage.toml"),
                "--out".into(),
                o("m"),
            ],
            Some(out("m")),
        ),
        (
            vec![
                "model".into(),
                "check".into(),
                "--model".into(),
                missing.clone(),
            ],
            None,
        ),
        (
            vec![
                "model".into(),
                "check".into(),
                "--model".into(),
                s.path("model.xml"),
            ],
            None,
        ),
        (
            vec!["dataset".into(), "verify".into(), missing.clone()],
            None,
        ),
        (
            vec!["dataset".into(), "verify".into(), s.path("empty_dir")],
            None,
        ),
        (
            vec![
                "dataset".into(),
                "merge".into(),
                "--out".into(),
                o("d"),
                missing.clone(),
            ],
            Some(out("d")),
        ),
        (
            vec![
                "dataset".into(),
                "export".into(),
                missing.clone(),
                "--out".into(),
                o("x.safetensors"),
            ],
            Some(out("x.safetensors")),
        ),
        (
            vec![
                "dataset".into(),
                "landmarks".into(),
                s.path("empty_dir"),
                "--from".into(),
                missing.clone(),
            ],
            None,
        ),
        (
            vec!["view".into(), missing.clone(), "--rerun".into(), o("v.rrd")],
            Some(out("v.rrd")),
        ),
        (
            vec![
                "generate".into(),
                "--samples".into(),
                "0".into(),
                "--out".into(),
                o("g"),
            ],
            Some(out("g")),
        ),
        (
            vec![
                "generate".into(),
                "--samples".into(),
                "5".into(),
                "--workers".into(),
                "0".into(),
                "--out".into(),
                o("g"),
            ],
            Some(out("g")),
        ),
        (
            vec![
                "generate".into(),
                "--samples".into(),
                "5".into(),
                "--shard".into(),
                "3/2".into(),
                "--out".into(),
                o("g"),
            ],
            Some(out("g")),
        ),
        (
            vec![
                "generate".into(),
                "--samples".into(),
                "5".into(),
                "--description".into(),
                s.path("garbage.toml"),
                "--out".into(),
                o("g"),
            ],
            Some(out("g")),
        ),
        (
            vec![
                "calibrate".into(),
                "--bus".into(),
                "serial:/dev/nonexistent".into(),
                "--out".into(),
                o("c.json"),
            ],
            Some(out("c.json")),
        ),
        (
            vec![
                "calibrate".into(),
                "--bus".into(),
                "carrier-pigeon".into(),
                "--out".into(),
                o("c.json"),
            ],
            Some(out("c.json")),
        ),
        (
            vec!["emulate".into(), "--model".into(), missing.clone()],
            None,
        ),
        (
            vec![
                "faces".into(),
                "import".into(),
                missing.clone(),
                "--out".into(),
                o("f"),
            ],
            Some(out("f")),
        ),
        (
            vec![
                "faces".into(),
                "from-dataset".into(),
                missing.clone(),
                "--out".into(),
                o("f"),
            ],
            Some(out("f")),
        ),
        (
            vec![
                "faces".into(),
                "generate".into(),
                "--prototypes".into(),
                "0".into(),
                "--out".into(),
                o("f"),
            ],
            Some(out("f")),
        ),
        (
            vec![
                "train".into(),
                "etm".into(),
                "--inv".into(),
                missing.clone(),
                "--out".into(),
                o("etm"),
            ],
            Some(out("etm")),
        ),
        (
            vec![
                "train".into(),
                "edm".into(),
                "--faces".into(),
                missing.clone(),
                "--out".into(),
                o("edm"),
            ],
            Some(out("edm")),
        ),
        (
            vec!["edm".into(), "infer".into(), s.path("garbage.png")],
            None,
        ),
        (
            vec![
                "edm".into(),
                "calibrate".into(),
                "--faces".into(),
                missing.clone(),
            ],
            None,
        ),
        (
            vec![
                "imitate".into(),
                "--image".into(),
                missing.clone(),
                "--out".into(),
                o("i"),
            ],
            Some(out("i")),
        ),
        (
            vec![
                "imitate".into(),
                "--image".into(),
                s.path("empty.png"),
                "--out".into(),
                o("i"),
            ],
            Some(out("i")),
        ),
        (
            // A picture, but no face in it for the detector to frame.
            vec![
                "imitate".into(),
                "--image".into(),
                s.path("blank.png"),
                "--out".into(),
                o("i"),
            ],
            Some(out("i")),
        ),
        (
            vec![
                "identify".into(),
                missing.clone(),
                "--out".into(),
                o("id.toml"),
            ],
            Some(out("id.toml")),
        ),
        (
            vec![
                "experiment".into(),
                "sim2real".into(),
                "--variant".into(),
                missing.clone(),
                "--out".into(),
                o("s2r"),
            ],
            Some(out("s2r")),
        ),
        (
            vec![
                "eval".into(),
                "imitation".into(),
                "--faces".into(),
                missing.clone(),
                "--out".into(),
                o("ei"),
            ],
            Some(out("ei")),
        ),
        (
            vec![
                "eval".into(),
                "etm".into(),
                "--inv".into(),
                missing.clone(),
                "--etm".into(),
                missing.clone(),
            ],
            None,
        ),
        (
            vec![
                "eval".into(),
                "representations".into(),
                missing.clone(),
                "--out".into(),
                o("er"),
            ],
            Some(out("er")),
        ),
        (
            vec![
                "eval".into(),
                "perceived".into(),
                "--model".into(),
                missing.clone(),
                "--out".into(),
                o("ep"),
            ],
            Some(out("ep")),
        ),
        (
            vec![
                "eval".into(),
                "expressions".into(),
                "--shift-px".into(),
                "-1".into(),
                "--out".into(),
                o("ex"),
            ],
            Some(out("ex")),
        ),
        (vec!["detect".into(), missing.clone()], None),
        (vec!["detect".into(), s.path("empty.png")], None),
        (vec!["judge".into(), s.path("garbage.png")], None),
        (vec!["fit".into(), missing.clone()], None),
    ];
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|(args, out)| refuses(args, out.as_deref()).err())
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} bad command lines were not refused cleanly:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}
