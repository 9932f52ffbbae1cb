//! `facetwin_collect::generate::run` called directly (no binary): a seed gives the same shard
//! bytes whatever the worker count, and a run cut short resumes to the bytes of an uninterrupted
//! one. Small images (64 px) and 12 samples keep each run to a second or two.

use std::path::{Path, PathBuf};

use facetwin_collect::CollectError;
use facetwin_collect::generate::{self, GenConfig, ModelSource, RunOptions};
use facetwin_mjcf::Description;
use facetwin_recordings::{Dataset, Manifest, SampleStatus, StatusFilter};

const SAMPLES: u64 = 12;
const SHARD_SIZE: u64 = 4;
const IMAGE_SIZE_PX: u32 = 64;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-collect-gen-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// What `facetwin generate --size 64` asks for by default.
fn config() -> GenConfig {
    GenConfig::plain(IMAGE_SIZE_PX, 200)
}

fn options(out: &Path, workers: usize, resume: bool) -> RunOptions {
    RunOptions {
        out: out.to_path_buf(),
        workers,
        resume,
        force: false,
        partition: (0, 1),
        rerun: None,
        cache_dir: facetwin_sim::default_cache_dir(),
    }
}

fn run(out: &Path, seed: u64, workers: usize, resume: bool) -> facetwin_collect::Result<Manifest> {
    let src = ModelSource::Description(Box::new(Description::embedded()));
    generate::run(
        config(),
        seed,
        SAMPLES,
        SHARD_SIZE,
        &src,
        &options(out, workers, resume),
    )
}

/// File names and bytes of every file in `dir` (shards, manifest, any leftover), sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let bytes = std::fs::read(&p).unwrap();
            (name, bytes)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn a_seed_gives_byte_identical_shards_with_one_or_two_workers_and_another_seed_does_not() {
    let (a, b, c) = (tmp("w1"), tmp("w2"), tmp("seed6"));
    let m = run(&a, 5, 1, false).unwrap();
    assert_eq!(m.finished_samples(), SAMPLES);
    assert_eq!(m.shards.len(), 3);
    run(&b, 5, 2, false).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(
        fa.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        [
            "manifest.json",
            "shard-000000.mcap",
            "shard-000001.mcap",
            "shard-000002.mcap"
        ]
    );
    assert!(fa == fb, "the dataset differs between 1 and 2 workers");

    run(&c, 6, 1, false).unwrap();
    let fc = files(&c);
    assert!(
        fc[1].1 != fa[1].1,
        "seed 6 gave the same first shard as seed 5"
    );

    // Read back: every sample in index order, settled, with an image and landmarks.
    let ds = Dataset::open(&a).unwrap();
    let samples: Vec<_> = ds.samples(StatusFilter::All).map(|s| s.unwrap()).collect();
    assert_eq!(
        samples.iter().map(|s| s.index).collect::<Vec<_>>(),
        (0..SAMPLES).collect::<Vec<_>>()
    );
    for s in &samples {
        assert_eq!(s.status, SampleStatus::Ok, "sample {}", s.index);
        assert!(s.image.starts_with(b"\x89PNG"), "sample {}", s.index);
        assert!(s.landmarks_visible.iter().filter(|v| **v).count() > 50);
    }
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Leaves `dir` as a run killed while writing its last shard does: the manifest no longer lists
/// the shard, and its file is a half-written `.tmp`.
fn cut_last_shard(dir: &Path) {
    let mut m = Manifest::open(dir).unwrap();
    let last = m.shards.pop().unwrap();
    m.counts.ok -= last.counts.ok;
    m.counts.diverged -= last.counts.diverged;
    m.counts.not_settled -= last.counts.not_settled;
    m.counts.safety -= last.counts.safety;
    m.write(dir).unwrap();
    let shard = dir.join(&last.file);
    let bytes = std::fs::read(&shard).unwrap();
    std::fs::remove_file(&shard).unwrap();
    std::fs::write(
        dir.join(format!("{}.tmp", last.file)),
        &bytes[..bytes.len() / 2],
    )
    .unwrap();
}

#[test]
fn a_run_cut_short_is_refused_without_resume_and_resumes_to_the_same_bytes() {
    let (reference, cut) = (tmp("ref"), tmp("cut"));
    run(&reference, 9, 1, false).unwrap();
    run(&cut, 9, 1, false).unwrap();
    cut_last_shard(&cut);
    assert_eq!(Manifest::open(&cut).unwrap().finished_samples(), 8);

    // A plain run again refuses to touch the unfinished dataset, and says how far it got.
    match run(&cut, 9, 1, false) {
        Err(CollectError::AlreadyHoldsDataset {
            finished_shards,
            total_shards,
            ..
        }) => assert_eq!((finished_shards, total_shards), (2, 3)),
        other => panic!("expected AlreadyHoldsDataset, got {other:?}"),
    }

    let m = run(&cut, 9, 1, true).unwrap();
    assert_eq!(m.finished_samples(), SAMPLES);
    assert!(
        files(&cut) == files(&reference),
        "the resumed dataset (leftover .tmp included) differs from an uninterrupted one"
    );
    let _ = std::fs::remove_dir_all(&reference);
    let _ = std::fs::remove_dir_all(&cut);
}

#[test]
fn bad_options_are_typed_errors_before_anything_is_written() {
    let out = tmp("bad");
    let src = ModelSource::Description(Box::new(Description::embedded()));
    let opts = options(&out, 1, false);
    match generate::run(config(), 0, 0, SHARD_SIZE, &src, &opts) {
        Err(CollectError::AtLeastOne { option }) => assert_eq!(option, "--samples"),
        other => panic!("expected AtLeastOne, got {other:?}"),
    }
    let mut cfg = config();
    cfg.sampler.vary = vec!["brow_wiggle".into()];
    match generate::run(cfg, 0, SAMPLES, SHARD_SIZE, &src, &opts) {
        Err(CollectError::UnknownActuator { name }) => assert_eq!(name, "brow_wiggle"),
        other => panic!("expected UnknownActuator, got {other:?}"),
    }
    assert!(!out.exists(), "a refused run created {}", out.display());
}
