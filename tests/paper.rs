//! `facetwin experiment paper --tiny`: the reproduce command runs every stage on a tiny
//! configuration and writes the docs' files, well formed, with the rows the paper-tables issue
//! asks for (the λ = 0 ablation, RG+ETM fed random e, the trivial baselines); a second run in
//! another folder gives the same tables byte for byte; a rerun in the same folder resumes.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-paper-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn paper(out: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["experiment", "paper", "--tiny", "--out"])
        .arg(out)
        .output()
        .expect("run facetwin");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "paper failed:\n{stderr}");
    stderr
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn paper_reproduces_every_table_with_its_baselines_and_resumes() {
    let a = tmp("a");
    paper(&a);
    let docs = a.join("docs");
    for png in [
        "closed_loop.png",
        "tsne_representations.png",
        "faces_prototypes.png",
        "imitate_example.png",
        "eval_imitation.png",
    ] {
        let b = std::fs::read(docs.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(b.starts_with(b"\x89PNG\r\n\x1a\n"), "{png} is not a PNG");
    }
    for json in [
        "table3_etm.json",
        "table3_etm_edm_target.json",
        "eval_representations.json",
        "eval_imitation.json",
    ] {
        serde_json::from_str::<serde_json::Value>(&read(&docs.join(json)))
            .unwrap_or_else(|e| panic!("{json}: {e}"));
    }
    // One EDM per seed and their ensemble; the one with the best validation imitation serves
    // everything after.
    let edm_choice: serde_json::Value =
        serde_json::from_str(&read(&docs.join("edm_choice.json"))).unwrap();
    let candidates = edm_choice["validation"].as_array().unwrap();
    let folders: Vec<&str> = candidates
        .iter()
        .map(|v| v["folder"].as_str().unwrap())
        .collect();
    assert_eq!(
        folders,
        ["edm_seed-0", "edm_seed-1", "edm_ensemble"],
        "{edm_choice}"
    );
    let chosen = edm_choice["chosen"].as_str().unwrap();
    let best_acc = candidates
        .iter()
        .map(|v| v["accuracy"].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    assert_eq!(
        candidates
            .iter()
            .find(|v| v["folder"].as_str() == Some(chosen))
            .and_then(|v| v["accuracy"].as_f64()),
        Some(best_acc),
        "{edm_choice}"
    );
    // The ensemble reads through its members, named relative to it, and the default models
    // carry whichever EDM was chosen, members included.
    let ensemble: serde_json::Value = serde_json::from_str(&read(
        &a.join("edm_ensemble").join("edm").join("ensemble.json"),
    ))
    .unwrap();
    assert_eq!(
        ensemble["members"],
        serde_json::json!(["../../edm_seed-0/edm", "../../edm_seed-1/edm"])
    );
    let default_edm = a.join("default_models").join("edm");
    if chosen == "edm_ensemble" {
        for k in 0..2 {
            assert!(
                default_edm
                    .join(format!("member-{k}"))
                    .join("edm.safetensors")
                    .exists()
            );
        }
    } else {
        assert!(default_edm.join("edm.safetensors").exists());
    }
    let edm_dir = a.join(chosen).join("edm");
    // The EDM reads human faces relative to its reading of the calibration set's neutral faces,
    // and the default models carry that calibration with the weights.
    let neutral: serde_json::Value =
        serde_json::from_str(&read(&edm_dir.join("human_neutral.json"))).unwrap();
    assert_eq!(
        neutral["neutral_faces"], 2,
        "one neutral face per morphology"
    );
    assert_eq!(neutral["expression"].as_array().unwrap().len(), 20);
    let cal_faces = std::fs::read(a.join("prototypes_cal").join("faces.safetensors")).unwrap();
    assert_eq!(
        neutral["faces_sha256"].as_str().unwrap(),
        facetwin_recordings::fsutil::sha256_hex(&cal_faces)
    );
    assert_eq!(
        read(&edm_dir.join("human_neutral.json")),
        read(
            &a.join("default_models")
                .join("edm")
                .join("human_neutral.json")
        )
    );
    let t3 = read(&docs.join("table3_etm.md"));
    for row in [
        "ETM (ours, λ = ",
        "ETM λ = 0 (L_com only)",
        "RG+ETM (random e into our ETM)",
        "NN (command of the nearest training e)",
        "mean training command",
        "zeros (every actuator at 0)",
        "true command, replayed from rest",
    ] {
        assert!(t3.contains(row), "Table III lacks `{row}`:\n{t3}");
    }
    assert!(t3.contains("In closed loop our ETM **"), "{t3}");
    // docs/results.md gathers the run's reports: Table III's rows are there, under its section.
    let results = read(&docs.join("results.md"));
    let section = results
        .split("## Table III: the ETM, targets from the landmark fit")
        .nth(1)
        .unwrap_or_else(|| panic!("results.md lacks Table III:\n{results}"));
    assert!(section.contains("zeros (every actuator at 0)"), "{results}");
    let reps = read(&docs.join("eval_representations.md"));
    for row in ["zeros (no AU", "prior mean", "The paper's CV", "| EDM |"] {
        assert!(reps.contains(row), "Tables I/II lack `{row}`:\n{reps}");
    }
    // RG+ETM feeds random e at test time: its commands are not the ETM's.
    let rows: serde_json::Value =
        serde_json::from_str(&read(&docs.join("table3_etm.json"))).unwrap();
    let mse = |name: &str| {
        rows.as_array()
            .unwrap()
            .iter()
            .find(|r| r["method"].as_str().unwrap().starts_with(name))
            .map(|r| r["command_mse"]["mean"].as_f64().unwrap())
            .unwrap()
    };
    assert_ne!(mse("RG+ETM"), mse("ETM (ours"));
    let imi = read(&docs.join("eval_imitation.md"));
    // Our row names the expression gain chosen on the validation prototypes (`EDM → ×2 → ETM`)
    // unless it is 1 (`EDM → ETM`).
    assert!(
        imi.lines()
            .any(|l| l.starts_with("| EDM → ") && l.contains(" → ETM")),
        "eval imitation lacks our EDM → ETM row:\n{imi}"
    );
    for row in [
        "ours)",
        "NN in landmark space",
        "RG (random commands)",
        "twin at neutral",
        "Confusion matrix",
        "Where the chain breaks",
    ] {
        assert!(imi.contains(row), "eval imitation lacks `{row}`:\n{imi}");
    }
    // The EDM learned from the humans and from the twin's train/validation frames, never a test
    // frame (domain adaptation without leaking Table III's test samples).
    let edm: serde_json::Value =
        serde_json::from_str(&read(&a.join("edm_seed-0").join("edm").join("config.json"))).unwrap();
    let sets = edm["data_sets"].as_array().unwrap();
    assert_eq!(sets.len(), 2, "{edm}");
    assert!(sets[1]["path"].as_str().unwrap().ends_with("robot_faces"));
    let robot = |k: &str| sets[1][k].as_u64().unwrap();
    assert!(
        robot("train_images") > 0 && robot("validation_images") > 0,
        "{edm}"
    );
    assert!(
        robot("train_images") + robot("validation_images") < robot("images"),
        "a test-split frame was read: {edm}"
    );
    // The ETM that serves the imitation was chosen on the validation prototypes, by accuracy.
    let choice: serde_json::Value =
        serde_json::from_str(&read(&docs.join("etm_choice.json"))).unwrap();
    let chosen = choice["chosen"].as_str().unwrap();
    assert!(
        chosen.starts_with("paired/lambda-") || chosen.starts_with("humans/lambda-"),
        "{choice}"
    );
    // Both pipelines at each of the tiny configuration's two λ, and the chosen one scores best.
    let validation = choice["validation"].as_array().unwrap();
    assert_eq!(validation.len(), 4, "{choice}");
    let best = validation
        .iter()
        .map(|v| v["accuracy"].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    let chosen_acc = validation
        .iter()
        .find(|v| v["etm"] == chosen)
        .and_then(|v| v["accuracy"].as_f64())
        .unwrap();
    assert_eq!(chosen_acc, best, "{choice}");
    // The refinement's step count and the expression gain, too, are chosen on the validation
    // prototypes (every pair of the grid scored), and the default models carry them.
    let refine: serde_json::Value =
        serde_json::from_str(&read(&docs.join("refine_choice.json"))).unwrap();
    let steps = refine["chosen_steps"].as_u64().unwrap();
    let gain = refine["chosen_gain"].as_f64().unwrap();
    let scored = refine["validation"].as_array().unwrap();
    assert_eq!(
        scored
            .iter()
            .map(|v| (
                v["steps"].as_u64().unwrap(),
                v["expression_gain"].as_f64().unwrap()
            ))
            .collect::<Vec<_>>(),
        vec![(0, 1.0), (0, 2.0), (5, 1.0), (5, 2.0)],
        "{refine}"
    );
    // A gain above 1 may be chosen only where the outside judge recognises more imitations than
    // at gain 1 with the same steps; the chosen one is the most accurate of those allowed.
    let fer = |steps: u64, gain: f64| {
        scored
            .iter()
            .find(|v| {
                v["steps"].as_u64() == Some(steps) && v["expression_gain"].as_f64() == Some(gain)
            })
            .and_then(|v| v["fer_accuracy"].as_f64())
            .unwrap()
    };
    for v in scored {
        let (s, g) = (
            v["steps"].as_u64().unwrap(),
            v["expression_gain"].as_f64().unwrap(),
        );
        assert_eq!(
            v["eligible"].as_bool(),
            Some(g == 1.0 || fer(s, g) > fer(s, 1.0)),
            "{refine}"
        );
    }
    let best = scored
        .iter()
        .filter(|v| v["eligible"].as_bool() == Some(true))
        .map(|v| v["accuracy"].as_f64().unwrap())
        .fold(f64::MIN, f64::max);
    let chosen = scored
        .iter()
        .find(|v| v["steps"].as_u64() == Some(steps) && v["expression_gain"].as_f64() == Some(gain))
        .unwrap();
    assert_eq!(chosen["eligible"].as_bool(), Some(true), "{refine}");
    assert_eq!(chosen["accuracy"].as_f64().unwrap(), best, "{refine}");
    // Every seed's own pipeline on the test prototypes, retrained whole from its seed: its
    // ETM-INV, too, was trained from that seed.
    let retrained: serde_json::Value =
        serde_json::from_str(&read(&docs.join("eval_imitation_retrainings.json"))).unwrap();
    let seeds: Vec<u64> = retrained["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [0, 1], "{retrained}");
    for seed in seeds {
        let inv: serde_json::Value = serde_json::from_str(&read(
            &a.join(format!("edm_seed-{seed}"))
                .join("etm_inv_edm")
                .join("config.json"),
        ))
        .unwrap();
        assert_eq!(inv["train"]["seed"].as_u64(), Some(seed), "{inv}");
    }
    let carried: serde_json::Value = serde_json::from_str(&read(
        &a.join("default_models").join("etm").join("refine.json"),
    ))
    .unwrap();
    assert_eq!(carried["steps"].as_u64(), Some(steps), "{carried}");
    assert_eq!(carried["expression_gain"].as_f64(), Some(gain), "{carried}");
    // The final evaluation ran with the chosen gain.
    let evaluated: serde_json::Value =
        serde_json::from_str(&read(&docs.join("eval_imitation.json"))).unwrap();
    assert_eq!(
        evaluated["expression_gain"].as_f64(),
        Some(gain),
        "{evaluated}"
    );
    assert_eq!(
        evaluated["refine_steps"].as_u64(),
        Some(steps),
        "{evaluated}"
    );
    let run: serde_json::Value = serde_json::from_str(&read(&a.join("run.json"))).unwrap();
    assert_eq!(run["config"]["seed"], 0);
    // The commit of this checkout (when the tests run in one, as in CI), not a placeholder.
    let recorded = run["commit"].as_str().unwrap_or_default();
    match std::process::Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "HEAD"])
        .output()
    {
        Ok(o) if o.status.success() => {
            let head = String::from_utf8_lossy(&o.stdout).trim().to_string();
            assert!(
                recorded == head || recorded == format!("{head}-dirty"),
                "run.json records commit {recorded:?}, the checkout is at {head}"
            );
        }
        _ => assert_eq!(recorded, "unknown", "no git checkout here"),
    }

    // Same configuration, another folder: the same tables.
    let b = tmp("b");
    paper(&b);
    for md in [
        "table3_etm.md",
        "table3_etm_edm_target.md",
        "eval_representations.md",
        "eval_imitation.md",
        "eval_imitation_retrainings.md",
    ] {
        assert_eq!(
            read(&a.join("docs").join(md)),
            read(&b.join("docs").join(md)),
            "{md}"
        );
    }
    // A rerun in the same folder skips every finished stage, and keeps their recorded times, also
    // when one of them has none (a stage that was itself resumed records `null`).
    let mut run_before = run.clone();
    run_before["stages"][0][1] = serde_json::Value::Null;
    std::fs::write(a.join("run.json"), run_before.to_string()).unwrap();
    let again = paper(&a);
    assert!(!again.contains("Table III (fit target) ..."), "{again}");
    assert!(again.contains("done before, skipped"), "{again}");
    let rerun: serde_json::Value = serde_json::from_str(&read(&a.join("run.json"))).unwrap();
    let stages = rerun["stages"].as_array().unwrap();
    assert!(stages[0][1].is_null(), "{rerun}");
    assert!(
        stages[1..].iter().all(|s| s[1].is_f64()),
        "the rerun lost the stages' times: {rerun}"
    );
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}
