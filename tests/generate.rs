//! `facetwin generate` end to end: determinism across worker counts and processes, SIGKILL +
//! `--resume`, `--shard K/N` + `dataset merge`, randomisation records, bad input, `view`.
//! Small images (64 px) keep every run to a second or two.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use facetwin_recordings::{Dataset, SampleStatus, StatusFilter};

mod common;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_facetwin"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-gen-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SMALL: &[&str] = &[
    "--samples",
    "12",
    "--shard-size",
    "4",
    "--size",
    "64",
    "--seed",
    "5",
];

fn generate(out: &Path, extra: &[&str]) -> Output {
    let o = bin()
        .arg("generate")
        .args(SMALL)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("runs");
    assert!(
        o.status.success(),
        "generate {extra:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Shard file names and bytes, sorted.
fn shards(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name()?.to_str()?.to_string();
            name.ends_with(".mcap")
                .then(|| (name, std::fs::read(&p).unwrap()))
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_gives_byte_identical_shards_with_one_or_two_workers() {
    let (a, b) = (tmp("w1"), tmp("w2"));
    generate(&a, &["--workers", "1"]);
    generate(&b, &["--workers", "2"]);
    let (sa, sb) = (shards(&a), shards(&b));
    assert_eq!(sa.len(), 3);
    assert!(sa == sb, "shards differ between 1 and 2 workers");
    assert_eq!(
        std::fs::read(a.join("manifest.json")).unwrap(),
        std::fs::read(b.join("manifest.json")).unwrap()
    );
    // A different seed gives different data.
    let c = tmp("seed6");
    let o = bin()
        .arg("generate")
        .args([
            "--samples",
            "12",
            "--shard-size",
            "4",
            "--size",
            "64",
            "--seed",
            "6",
            "--out",
        ])
        .arg(&c)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(shards(&c)[0].1 != sa[0].1);
    // Reading back: 12 samples in index order, all ok, landmarks and images present.
    let ds = Dataset::open(&a).unwrap();
    let samples: Vec<_> = ds.samples(StatusFilter::All).map(|s| s.unwrap()).collect();
    assert_eq!(
        samples.iter().map(|s| s.index).collect::<Vec<_>>(),
        (0..12).collect::<Vec<_>>()
    );
    for s in &samples {
        assert_eq!(s.status, SampleStatus::Ok, "sample {}", s.index);
        assert!(s.image.starts_with(b"\x89PNG"));
        assert!(s.landmarks_visible.iter().filter(|v| **v).count() > 50);
        // Eyes and neck stay neutral by default.
        assert_eq!(
            s.command[23..],
            facetwin_mjcf::actuators::neutral_command()[23..]
        );
    }
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// With the workers filling the cores, `generate` has llvmpipe rasterise in the calling thread
/// (`collect/src/rasteriser.rs`); a user's `LP_NUM_THREADS` wins. Either way the images are the same.
#[test]
fn rasteriser_threads_do_not_change_the_dataset() {
    let run = |out: &Path, lp: Option<&str>| {
        let mut c = bin();
        c.args([
            "generate",
            "--samples",
            "6",
            "--shard-size",
            "3",
            "--size",
            "224",
        ])
        .args(["--seed", "9", "--workers", "2", "--out"])
        .arg(out);
        match lp {
            Some(v) => c.env("LP_NUM_THREADS", v),
            None => c.env_remove("LP_NUM_THREADS"),
        };
        let o = c.output().expect("runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (a, b) = (tmp("lp-default"), tmp("lp-4"));
    run(&a, None);
    run(&b, Some("4"));
    let (sa, sb) = (shards(&a), shards(&b));
    assert_eq!(sa.len(), 2);
    assert!(sa == sb, "llvmpipe's thread count changed the shards");
}

#[test]
fn sigkill_then_resume_loses_and_duplicates_nothing() {
    let reference = tmp("ref");
    let cut = tmp("cut");
    let args = [
        "--samples",
        "40",
        "--shard-size",
        "4",
        "--size",
        "64",
        "--seed",
        "9",
        "--workers",
        "1",
    ];
    let o = bin()
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(&reference)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut child = bin()
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(&cut)
        .spawn()
        .unwrap();
    // Kill it once at least one shard is finished (or after a while, wherever it is).
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if std::fs::read_to_string(cut.join("manifest.json"))
            .is_ok_and(|m| m.contains("shard-000001.mcap"))
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let listed_before = facetwin_recordings::Manifest::open(&cut)
        .unwrap()
        .shards
        .len();
    assert!(
        listed_before < 10,
        "killed too late to test anything ({listed_before} shards done)"
    );
    // What is there is valid, and a plain rerun refuses to overwrite it.
    let v = bin()
        .args(["dataset", "verify"])
        .arg(&cut)
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stdout));
    let again = bin()
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(&cut)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    let o = bin()
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(&cut)
        .arg("--resume")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        shards(&cut) == shards(&reference),
        "resumed dataset differs from an uninterrupted one"
    );
    assert_eq!(
        std::fs::read(cut.join("manifest.json")).unwrap(),
        std::fs::read(reference.join("manifest.json")).unwrap()
    );
    assert!(
        !std::fs::read_dir(&cut).unwrap().any(|e| e
            .unwrap()
            .path()
            .to_string_lossy()
            .ends_with(".tmp")),
        "no leftover .tmp after resume"
    );
    let _ = std::fs::remove_dir_all(&reference);
    let _ = std::fs::remove_dir_all(&cut);
}

#[test]
fn resume_with_another_config_is_refused_naming_the_field() {
    let d = tmp("cfg");
    generate(&d, &["--workers", "1"]);
    let o = bin()
        .arg("generate")
        .args(SMALL)
        .arg("--out")
        .arg(&d)
        .args(["--resume", "--strategy", "sparse"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("strategy"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn shard_parts_in_separate_processes_merge_into_the_single_run() {
    let (p0, p1, merged, whole) = (tmp("p0"), tmp("p1"), tmp("merged"), tmp("whole"));
    let spawn = |out: &Path, shard: &str| {
        bin()
            .arg("generate")
            .args(SMALL)
            .arg("--out")
            .arg(out)
            .args(["--workers", "1", "--shard", shard])
            .spawn()
            .unwrap()
    };
    let (mut c0, mut c1) = (spawn(&p0, "0/2"), spawn(&p1, "1/2"));
    assert!(c0.wait().unwrap().success() && c1.wait().unwrap().success());
    assert_eq!(shards(&p0).len(), 2, "part 0 of 2 does shards 0 and 2");
    assert_eq!(shards(&p1).len(), 1);
    // The index also comes from SLURM's environment.
    let o = bin()
        .arg("generate")
        .args(SMALL)
        .arg("--out")
        .arg(&whole)
        .args(["--shard", "2"])
        .env("SLURM_ARRAY_TASK_ID", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(shards(&whole) == shards(&p1));
    let _ = std::fs::remove_dir_all(&whole);
    generate(&whole, &[]);
    let o = bin()
        .args(["dataset", "merge", "--out"])
        .arg(&merged)
        .arg(&p0)
        .arg(&p1)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        shards(&merged) == shards(&whole),
        "merged parts differ from one run"
    );
    // Mismatched configs are refused.
    let other = tmp("other");
    generate(&other, &["--strategy", "mixture"]);
    let o = bin()
        .args(["dataset", "merge", "--out"])
        .arg(tmp("bad-merge"))
        .arg(&p0)
        .arg(&other)
        .output()
        .unwrap();
    assert!(!o.status.success());
    for d in [p0, p1, merged, whole, other] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn randomisation_is_recorded_per_sample_and_models_vary_per_shard() {
    let d = tmp("dr");
    generate(
        &d,
        &[
            "--randomise",
            "lighting,camera,background,noise,jpeg,stiffness",
            "--strategy",
            "sparse",
        ],
    );
    let samples: Vec<_> = Dataset::open(&d)
        .unwrap()
        .samples(StatusFilter::All)
        .map(|s| s.unwrap())
        .collect();
    for s in &samples {
        for k in [
            "light_yaw_rad",
            "camera_dx_m",
            "backdrop_r",
            "noise_sigma",
            "jpeg_quality",
            "silicone_young_scale",
        ] {
            assert!(
                s.randomisation.contains_key(k),
                "sample {} lacks {k}",
                s.index
            );
        }
        assert_eq!(s.image_format, "jpeg");
        assert!(s.image.starts_with(&[0xFF, 0xD8]), "JPEG bytes");
    }
    assert_ne!(
        samples[0].randomisation["light_yaw_rad"],
        samples[1].randomisation["light_yaw_rad"]
    );
    assert_ne!(
        samples[0].model_hash, samples[4].model_hash,
        "shards 0 and 1 use different model instances"
    );
    assert_eq!(
        samples[0].model_hash, samples[3].model_hash,
        "one model per shard"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_is_one_clear_error_before_any_work() {
    let d = tmp("bad");
    for (args, want) in [
        (vec!["--vary", "jaw_open,nose_wiggle"], "nose_wiggle"),
        (vec!["--randomise", "fog"], "fog"),
        (vec!["--samples", "0"], "--samples"),
        (vec!["--bus", "serial:/dev/ttyUSB0"], "camera source"),
    ] {
        let o = bin()
            .arg("generate")
            .arg("--out")
            .arg(&d)
            .args(&args)
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(want), "{args:?}: {e}");
        assert!(!d.join("manifest.json").exists(), "{args:?} started work");
    }
    let o = bin()
        .arg("generate")
        .args(["--out", "/proc/facetwin-cannot-write-here"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("/proc/facetwin-cannot-write-here"),
        "{e}"
    );
}

#[test]
fn verify_names_a_corrupted_shard_and_view_writes_a_recording() {
    let d = tmp("corrupt");
    generate(&d, &["--skin"]);
    let rrd = d.join("view.rrd");
    let o = bin()
        .arg("view")
        .arg(&d)
        .arg("--rerun")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    let shard = d.join("shard-000001.mcap");
    let mut bytes = std::fs::read(&shard).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xFF;
    std::fs::write(&shard, bytes).unwrap();
    let o = bin().args(["dataset", "verify"]).arg(&d).output().unwrap();
    let text =
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && text.contains("shard-000001.mcap"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn trajectory_samples_follow_the_stepper_profile_smoothly() {
    let d = tmp("traj");
    generate(&d, &["--strategy", "trajectory"]);
    let samples: Vec<_> = Dataset::open(&d)
        .unwrap()
        .samples(StatusFilter::All)
        .map(|s| s.unwrap())
        .collect();
    // Within a shard, consecutive positions move by at most what the profile allows in one period.
    let jaw = facetwin_mjcf::actuators::actuator_by_name("jaw_open").unwrap();
    let max_step = jaw.max_speed_si * 0.08 + 1e-9;
    for w in samples
        .windows(2)
        .filter(|w| w[0].index / 4 == w[1].index / 4)
    {
        let dj = (w[1].positions_si[jaw.index] - w[0].positions_si[jaw.index]).abs();
        assert!(
            dj <= max_step * 1.01,
            "jaw jumped {dj} rad in one period (max {max_step})"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_shipped_slurm_script_runs_as_an_array_and_its_parts_merge() {
    let data = tmp("slurm");
    std::fs::create_dir_all(&data).unwrap();
    let script = manifest_dir().join("deploy/slurm/generate.sbatch");
    for task in ["0", "1"] {
        let o = Command::new("bash")
            .arg(&script)
            .env("FACETWIN", env!("CARGO_BIN_EXE_facetwin"))
            .env("DATA", &data)
            .env("NAME", "tiny")
            .env("SAMPLES", "12")
            .env("SEED", "5")
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env("SLURM_CPUS_PER_TASK", "1")
            .env("EXTRA_ARGS", "--shard-size 4 --size 64")
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "task {task}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let merged = data.join("tiny");
    let o = bin()
        .args(["dataset", "merge", "--out"])
        .arg(&merged)
        .arg(data.join("tiny.part-000"))
        .arg(data.join("tiny.part-001"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let whole = tmp("slurm-whole");
    generate(&whole, &[]);
    assert!(shards(&merged) == shards(&whole));
    let _ = std::fs::remove_dir_all(&data);
    let _ = std::fs::remove_dir_all(&whole);
}

/// `rerun file.mcap` opens a shard as it is: Rerun's MCAP importer turns our Foxglove messages into
/// its own image, camera and point archetypes. Needs the Rerun CLI (`scripts/test` installs it
/// and sets `FACETWIN_RERUN_CLI`); without it the test says so and passes.
#[test]
fn shards_open_in_rerun_as_images_cameras_and_points() {
    let Some(cli) = std::env::var_os("FACETWIN_RERUN_CLI") else {
        eprintln!("SKIPPED: FACETWIN_RERUN_CLI not set (scripts/test installs the Rerun CLI)");
        return;
    };
    let d = tmp("rerun-mcap");
    generate(&d, &[]);
    let rrd = d.join("shard0.rrd");
    let o = Command::new(&cli)
        .args(["mcap", "convert"])
        .arg(d.join("shard-000000.mcap"))
        .arg("-o")
        .arg(&rrd)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "rerun mcap convert: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = Command::new(&cli)
        .args(["rrd", "print", "-v"])
        .arg(&rrd)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    for want in [
        "/camera/image@EncodedImage:blob",
        "Pinhole:image_from_camera",
        "/face/landmarks3d@Points3D:positions",
        "/facetwin/sample",
    ] {
        assert!(
            text.contains(want),
            "Rerun's view of the shard lacks {want}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Two workers finish samples of two shards at once; the recording still gets them in `sample`
/// order, so every chunk's timelines are sorted (`rerun rrd stats`). Needs the Rerun CLI, as above.
#[test]
fn recording_from_two_workers_has_sorted_timelines() {
    let Some(cli) = std::env::var_os("FACETWIN_RERUN_CLI") else {
        eprintln!("SKIPPED: FACETWIN_RERUN_CLI not set (scripts/test installs the Rerun CLI)");
        return;
    };
    let d = tmp("rerun-order");
    let rrd = d.with_extension("rrd");
    generate(&d, &["--workers", "2", "--rerun", rrd.to_str().unwrap()]);
    let o = Command::new(&cli)
        .args(["rrd", "stats"])
        .arg(&rrd)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let unsorted = text
        .split("Unsorted timelines")
        .nth(1)
        .expect("rrd stats reports unsorted timelines");
    assert!(
        unsorted.contains("every timeline on every chunk is sorted"),
        "unsorted chunks: {}",
        &unsorted[..unsorted.len().min(2000)]
    );
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_file(&rrd);
}

#[test]
fn unsettled_samples_are_recorded_with_their_status_not_dropped() {
    let d = tmp("unsettled");
    let o = generate(&d, &["--settle-max-steps", "1"]);
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(summary.contains("not settled"), "{summary}");
    let all: Vec<_> = Dataset::open(&d)
        .unwrap()
        .samples(StatusFilter::All)
        .map(|s| s.unwrap())
        .collect();
    assert_eq!(all.len(), 12, "every sample is in the dataset");
    let unsettled = all
        .iter()
        .filter(|s| s.status == SampleStatus::NotSettled)
        .count();
    assert!(
        unsettled >= 10,
        "{unsettled} of 12 not settled with a 1-step budget"
    );
    let ok_only = Dataset::open(&d)
        .unwrap()
        .samples(StatusFilter::Only(SampleStatus::Ok))
        .count();
    assert_eq!(
        ok_only,
        12 - unsettled,
        "the reader's filter leaves them out"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn landmark_fit_of_a_twin_dataset_tracks_the_jaw_command() {
    let d = tmp("fit");
    let o = bin()
        .arg("generate")
        .args([
            "--samples",
            "16",
            "--shard-size",
            "16",
            "--size",
            "128",
            "--vary",
            "jaw_open",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = d.join("fits.jsonl");
    let o = bin()
        .arg("fit")
        .arg(&d)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        lines.len(),
        17,
        "the neutral calibration and one line per sample"
    );
    assert_eq!(lines[0]["neutral"], true);
    let samples: Vec<_> = Dataset::open(&d)
        .unwrap()
        .samples(StatusFilter::All)
        .map(|s| s.unwrap())
        .collect();
    let jaw_cmd: Vec<f64> = samples.iter().map(|s| s.command[21]).collect();
    let jaw_fit: Vec<f64> = lines[1..]
        .iter()
        .map(|l| l["jaw_rad"].as_f64().unwrap())
        .collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mc, mf) = (mean(&jaw_cmd), mean(&jaw_fit));
    let cov: f64 = jaw_cmd
        .iter()
        .zip(&jaw_fit)
        .map(|(a, b)| (a - mc) * (b - mf))
        .sum();
    let sc: f64 = jaw_cmd.iter().map(|a| (a - mc).powi(2)).sum::<f64>().sqrt();
    let sf: f64 = jaw_fit.iter().map(|b| (b - mf).powi(2)).sum::<f64>().sqrt();
    let corr = cov / (sc * sf);
    assert!(
        corr > 0.95,
        "fitted jaw angle follows the jaw_open command: correlation {corr}"
    );
    for l in &lines[1..] {
        assert!(l["rms_px"].as_f64().unwrap() < 3.0, "{l}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn etm_inv_etm_table_iii_and_imitation_on_a_twin_dataset() {
    let d = tmp("etm");
    let o = bin()
        .arg("generate")
        .args([
            "--samples",
            "400",
            "--shard-size",
            "100",
            "--size",
            "96",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (inv, etm, ev) = (d.join("inv"), d.join("etm"), d.join("eval"));
    let small = ["--hidden", "128,128", "--epochs", "100", "--patience", "15"];
    let o = bin()
        .args(["train", "etm-inv"])
        .arg(&d)
        .arg("--out")
        .arg(&inv)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(inv.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["target"], "fit");
    assert_eq!(cfg["dataset_manifest_sha256"].as_str().unwrap().len(), 64);
    let o = bin()
        .args(["train", "etm", "--inv"])
        .arg(&inv)
        .arg("--out")
        .arg(&etm)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["eval", "etm", "--closed-loop", "5", "--inv"])
        .arg(&inv)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(&ev)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(ev.join("table3.json")).unwrap()).unwrap();
    let mse = |name: &str| {
        t.iter()
            .find(|r| r["method"].as_str().unwrap().starts_with(name))
            .unwrap()["command_mse"]["mean"]
            .as_f64()
            .unwrap()
    };
    for row in [
        "ETM (ours",
        "ETM λ = 0 (L_com only)",
        "RI (random init)",
        "RI-10",
        "RG+ETM",
        "NN",
        "mean training command",
        "zeros",
        "true command",
    ] {
        assert!(
            t.iter()
                .any(|r| r["method"].as_str().unwrap().starts_with(row)),
            "Table III has a `{row}` row"
        );
    }
    assert_eq!(
        mse("true command"),
        0.0,
        "the reference row replays the held-out commands themselves"
    );
    assert!(
        t.iter().all(|r| r["closed_loop_expression_mse"]["mean"]
            .as_f64()
            .is_some_and(f64::is_finite)),
        "closed-loop errors for every method"
    );
    assert!(ev.join("closed_loop.png").exists());
    assert!(
        mse("ETM") < mse("RI "),
        "the trained ETM beats its random initialisation: {} vs {}",
        mse("ETM"),
        mse("RI ")
    );
    // Imitation end to end: a tiny EDM, then image → EDM → e → ETM → a → the twin.
    let faces = d.join("faces");
    let o = bin()
        .args([
            "faces",
            "generate",
            "--samples",
            "20",
            "--size",
            "64",
            "--out",
        ])
        .arg(&faces)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let edm = d.join("edm");
    let o = bin()
        .args(["train", "edm"])
        .arg(&faces)
        .arg("--out")
        .arg(&edm)
        .args(["--epochs", "1", "--width", "8", "--size", "32"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // An ETM trained on landmark-fit targets does not map e as the EDM reads it: refused.
    let imitated = d.join("imitated");
    let o = bin()
        .arg("imitate")
        .arg("--image")
        .arg(faces.join("preview.png"))
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(&imitated)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("trained on `fit` targets"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The paper's pipeline: ETM-INV on e as this EDM reads the twin's images, then the ETM.
    let (inv, etm) = (d.join("inv_edm"), d.join("etm_edm"));
    let o = bin()
        .args(["train", "etm-inv", "--target", "edm", "--edm"])
        .arg(&edm)
        .arg(&d)
        .arg("--out")
        .arg(&inv)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["train", "etm", "--lambda", "1", "--inv"])
        .arg(&inv)
        .arg("--out")
        .arg(&etm)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .arg("imitate")
        .arg("--image")
        .arg(faces.join("preview.png"))
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(&imitated)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("latency per frame"));
    assert!(imitated.join("preview_imitated.png").exists());
    // A video: three frames at 30 fps, recorded for Rerun, with latency per frame and stage.
    let frames = d.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for k in 0..3 {
        std::fs::copy(faces.join("preview.png"), frames.join(format!("f{k}.png"))).unwrap();
    }
    let video = d.join("video");
    let rrd = d.join("imitate.rrd");
    let o = bin()
        .arg("imitate")
        .arg("--dir")
        .arg(&frames)
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(&video)
        .args(["--frame-secs", "0.0333", "--rerun"])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("image → command"));
    let lat: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(video.join("latency.json")).unwrap())
            .unwrap();
    assert_eq!(lat["frames"].as_array().unwrap().len(), 3);
    assert!(
        lat["summary"]["image → command"]["p50_ms"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    for k in 0..3 {
        assert!(
            video.join(format!("f{k}_imitated.png")).exists(),
            "frame {k} written"
        );
    }
    assert!(
        std::fs::metadata(&rrd).unwrap().len() > 10_000,
        "the recording holds the frames"
    );
    let o = bin()
        .arg("imitate")
        .arg("--dir")
        .arg(&frames)
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(&video)
        .args(["--frame-secs", "0"])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--frame-secs"));
    // The same video on the real robot's serial bus (a virtual one here), paced to the wall
    // clock: three frames at 0.25 s take at least 0.75 s however fast they are read.
    let (_emu, pty) = common::start_emulator(&["--kinematic"]);
    let t0 = Instant::now();
    let o = bin()
        .arg("imitate")
        .arg("--dir")
        .arg(&frames)
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&etm)
        .arg("--out")
        .arg(d.join("serial"))
        .args(["--frame-secs", "0.25", "--bus-timeout-ms", "250", "--bus"])
        .arg(format!("serial:{pty}"))
        .output()
        .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout)
            .matches("sent to safe(serial:")
            .count(),
        3,
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        secs >= 0.75,
        "frames paced to the video: {secs:.2} s for 3 frames at 0.25 s"
    );
    // The ETM-INV folder is not an ETM: a clear error.
    let o = bin()
        .arg("imitate")
        .arg("--image")
        .arg(faces.join("preview.png"))
        .arg("--edm")
        .arg(&edm)
        .arg("--etm")
        .arg(&inv)
        .arg("--out")
        .arg(&imitated)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not an ETM"));
    // ETM-INV with e from the EDM on each image (the paper's way); without an EDM it is a clear error.
    let o = bin()
        .args(["train", "etm-inv"])
        .arg(&d)
        .arg("--target")
        .arg("edm")
        .arg("--edm")
        .arg(&edm)
        .arg("--out")
        .arg(d.join("inv_edm"))
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("inv_edm/config.json")).unwrap())
            .unwrap();
    assert_eq!(cfg["target"], "edm");
    let o = bin()
        .args(["train", "etm-inv"])
        .arg(&d)
        .args(["--target", "edm", "--out"])
        .arg(d.join("never"))
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--edm"));
    // Fine-tuning starts from a given ETM-INV.
    let o = bin()
        .args(["train", "etm-inv"])
        .arg(&d)
        .arg("--out")
        .arg(d.join("tuned"))
        .arg("--init")
        .arg(&inv)
        .args(small)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("tuned/config.json")).unwrap())
            .unwrap();
    assert_eq!(
        cfg["train"]["learning_rate"].as_f64(),
        Some(3e-5),
        "fine-tuning defaults to its own learning rate"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sim2real_experiment_writes_its_table_and_plot() {
    let d = tmp("s2r");
    let o = bin()
        .args([
            "experiment",
            "sim2real",
            "--nominal",
            "150",
            "--variant-samples",
            "260",
            "--seeds",
            "1",
            "--k",
            "0,50",
            "--identify-k",
            "20",
            "--identify-iterations",
            "1",
            "--size",
            "64",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("sim2real.json")).unwrap()).unwrap();
    assert_eq!(v["ks"], serde_json::json!([0, 50]));
    assert!(v["floor_mse"].is_array() || v["floor_mse"].is_number());
    let arms: Vec<&str> = v["arms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["arm"].as_str().unwrap())
        .collect();
    assert_eq!(
        arms,
        [
            "pretrained + fine-tuned",
            "variant alone",
            "identified twin + fine-tuned"
        ]
    );
    // Variant alone has no model at k = 0, a test error at k = 50.
    let alone = &v["arms"][1]["cells"];
    assert!(alone[0]["test_mse"].as_array().unwrap().is_empty());
    assert!(alone[1]["test_mse"][0].as_f64().is_some_and(f64::is_finite));
    // Every scored cell has a bootstrap interval around its mean; the baselines have a row each,
    // scored at every k (k = 0 from the twin's pretraining samples).
    for row in v["arms"]
        .as_array()
        .unwrap()
        .iter()
        .chain(v["baselines"].as_array().unwrap())
    {
        for c in row["cells"].as_array().unwrap() {
            if c["test_mse"].as_array().unwrap().is_empty() {
                assert!(c["test_mse_ci95"].is_null());
                continue;
            }
            let m = c["test_mse_mean"].as_f64().unwrap();
            let lo = c["test_mse_ci95"][0].as_f64().unwrap();
            let hi = c["test_mse_ci95"][1].as_f64().unwrap();
            assert!(lo <= m && m <= hi, "{} : {m} outside [{lo}, {hi}]", row);
        }
    }
    let baselines: Vec<&str> = v["baselines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["baseline"].as_str().unwrap())
        .collect();
    assert_eq!(
        baselines,
        [
            "baseline: zeros",
            "baseline: mean e of the training samples",
            "baseline: nearest neighbour in a"
        ]
    );
    for b in v["baselines"].as_array().unwrap() {
        assert_eq!(b["cells"].as_array().unwrap().len(), 2);
        assert!(
            b["cells"][0]["test_mse"][0]
                .as_f64()
                .is_some_and(f64::is_finite)
        );
    }
    // Exact labels: no second evaluation; every scored arm is compared with every baseline.
    assert!(v["exact_targets"].is_null());
    assert_eq!(v["comparisons"].as_array().unwrap().len(), 3 * (2 + 3));
    // And the arms with each other: one pair at k = 0 (variant alone has no model), three at 50.
    assert_eq!(v["arm_comparisons"].as_array().unwrap().len(), 1 + 3);
    let md = std::fs::read_to_string(d.join("sim2real.md")).unwrap();
    assert!(md.contains("| baseline: nearest neighbour in a |"), "{md}");
    assert!(md.contains("**Baselines against the arms**"), "{md}");
    assert!(d.join("identified.toml").exists());
    assert!(d.join("sim2real.png").exists() && d.join("sim2real.md").exists());
    // The variant really is another robot: its model differs from the twin's.
    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("nominal/manifest.json")).unwrap())
            .unwrap();
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("variant/manifest.json")).unwrap())
            .unwrap();
    assert_ne!(a["model_hashes"], b["model_hashes"]);
    let _ = std::fs::remove_dir_all(&d);
}

/// Guards the default of settling every sample from the settled neutral face: a sample's face (image and
/// landmarks) then depends on its command alone, so it is the same whether the sample is the
/// first of its shard or the fourth; `--sequential` keeps the history (and the difference).
#[test]
fn samples_settled_from_rest_do_not_depend_on_their_predecessors() {
    let faces = |dir: &Path| -> Vec<(Vec<u8>, Vec<[f64; 2]>)> {
        Dataset::open(dir)
            .unwrap()
            .samples(StatusFilter::All)
            .map(|s| s.unwrap())
            .map(|s| (s.image, s.landmarks_px))
            .collect()
    };
    let (a, b, c) = (tmp("rest4"), tmp("rest1"), tmp("seq4"));
    let base = ["--samples", "8", "--size", "64", "--seed", "3"];
    for (dir, extra) in [
        (&a, vec!["--shard-size", "4"]),
        (&b, vec!["--shard-size", "1"]),
        (&c, vec!["--shard-size", "4", "--sequential"]),
    ] {
        let o = bin()
            .arg("generate")
            .args(base)
            .args(&extra)
            .arg("--out")
            .arg(dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (fa, fb, fc) = (faces(&a), faces(&b), faces(&c));
    assert_eq!(fa.len(), 8);
    assert!(
        fa == fb,
        "from rest, a sample's face must not depend on the samples before it"
    );
    assert!(
        (1..4).any(|i| fa[i].1 != fc[i].1),
        "--sequential settles from the pose before, which moves the landmarks"
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(&d);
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
