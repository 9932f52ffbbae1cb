//! Expression targets of a detector-labelled dataset, as a real collection makes them: the robot's
//! neutral is calibrated through the same detector, so the detector's own gap at neutral is not
//! read as expression.

use std::path::{Path, PathBuf};

use facetwin_collect::generate::{GenConfig, ModelSource, RunOptions};
use facetwin_mjcf::Description;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("facetwin-collected-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Four frames of the twin at its neutral facial command (only the eyes' vergence varies, which no
/// facial landmark follows), 256 px, labelled by the detector as `experiment sim2real
/// --landmarks detector` labels a variant.
fn neutral_frames_labelled_by_the_detector(dir: &Path, cache: &Path) {
    let mut cfg = GenConfig::plain(256, 200);
    cfg.sampler.vary = vec!["eyes_vergence".to_string()];
    let opts = RunOptions {
        out: dir.to_path_buf(),
        workers: 1,
        resume: false,
        force: false,
        partition: (0, 1),
        rerun: None,
        cache_dir: cache.to_path_buf(),
    };
    let desc = Description::embedded();
    facetwin_collect::generate::run(
        cfg,
        0,
        4,
        4,
        &ModelSource::Description(Box::new(desc)),
        &opts,
    )
    .unwrap();
    let det = facetwin_collect::identify::detector_space::open_for(256).unwrap();
    let pts = dir.with_extension("pts");
    facetwin_learn::detect::detect_dataset(&det, dir, Some(&pts)).unwrap();
    facetwin_collect::pts_landmarks::attach(dir, &pts).unwrap();
}

/// A copy of a dataset whose samples carry no 3D landmarks (zeros), as a real robot's do.
fn without_3d(dir: &Path, to: &Path) {
    use facetwin_recordings::{Dataset, Manifest, StatusFilter};
    let ds = Dataset::open(dir).unwrap();
    let mut m = Manifest::create(to, ds.manifest().spec()).unwrap();
    let mut w = m.shard_writer(to, 0).unwrap();
    for s in ds.samples(StatusFilter::All) {
        let mut s = s.unwrap();
        s.landmarks_world_m.iter_mut().for_each(|p| *p = [0.0; 3]);
        w.write(&s).unwrap();
    }
    m.record_shard(to, w.finish().unwrap()).unwrap();
}

/// The squared norm of the mean target over the samples: the part of the targets that is one
/// offset shared by every sample.
fn shared_offset(t: &facetwin_learn::fit::FitTargets) -> f64 {
    let n = t.rows.len() as f64;
    let dims = t.rows[0].2.len();
    (0..dims)
        .map(|d| (t.rows.iter().map(|r| r.2[d]).sum::<f64>() / n).powi(2))
        .sum()
}

#[test]
fn the_detectors_gap_at_neutral_is_not_read_as_expression_when_the_neutral_is_calibrated_through_it()
 {
    let root = tmp("neutral");
    let (dir, cache) = (root.join("data"), root.join("cache"));
    neutral_frames_labelled_by_the_detector(&dir, &cache);
    let xml = facetwin_sim::materialise(&Description::embedded(), &cache).unwrap();
    let mut twin = facetwin_sim::FaceSim::load(&xml).unwrap();
    let det = facetwin_collect::identify::detector_space::open_for(256).unwrap();
    let through =
        facetwin_learn::collected::fit_targets_as_collected(&dir, &mut twin, &det, true).unwrap();
    assert_eq!(through.rows.len(), 4);
    // Calibrated on the exact projections, the same detected points read the detector's own gap
    // at neutral as one expression shared by every frame.
    let exact_neutral = facetwin_learn::fit::fit_targets(&dir, &mut twin).unwrap();
    let (t, x) = (shared_offset(&through), shared_offset(&exact_neutral));
    assert!(
        t < 0.1 * x,
        "shared offset through the detector {t:.4}, calibrated on the exact projections {x:.4}"
    );
    // The 2D-only fit (what a real collection has) is calibrated the same way.
    let flat =
        facetwin_learn::collected::fit_targets_as_collected(&dir, &mut twin, &det, false).unwrap();
    assert!(
        shared_offset(&flat) < x,
        "2D only {:.4} vs {x:.4}",
        shared_offset(&flat)
    );
    // A real robot's collection has no 3D landmarks: `fit_targets_for` (what `train etm-inv
    // --target fit` uses) then fits its 2D points as collected, instead of pulling them towards zeros.
    let real = root.join("real");
    without_3d(&dir, &real);
    let on_real = facetwin_learn::collected::fit_targets_for(&real, &mut twin).unwrap();
    assert_eq!(on_real.rows, flat.rows);
    let _ = std::fs::remove_dir_all(&root);
}
