//! `facetwin_collect::identify` called directly, on what decides a fit before any simulation:
//! which samples it may fit (the held-out ones never) and which parameters (a misspelt group is
//! an error naming it, not an empty fit).

use facetwin_collect::CollectError;
use facetwin_collect::identify::params::Space;
use facetwin_collect::identify::simulate::Recorded;
use facetwin_collect::identify::split_samples;
use facetwin_mjcf::{ACTUATOR_COUNT, Description};

fn recorded(index: u64) -> Recorded {
    Recorded {
        index,
        targets_si: [0.0; ACTUATOR_COUNT],
        px: vec![[1.0, 2.0]],
        visible: vec![true],
        world_m: None,
        width_px: 64,
        height_px: 64,
    }
}

#[test]
fn held_out_samples_are_never_fitted_and_the_fit_is_capped_in_index_order() {
    let all: Vec<Recorded> = (0..20).map(recorded).collect();
    let (fit, held) = split_samples(all, 6, |i| i % 4 == 0);
    assert_eq!(
        held.iter().map(|s| s.index).collect::<Vec<_>>(),
        [0, 4, 8, 12, 16]
    );
    assert_eq!(
        fit.iter().map(|s| s.index).collect::<Vec<_>>(),
        [1, 2, 3, 5, 6, 7]
    );
}

#[test]
fn parameter_groups_select_their_parameters_and_an_unknown_one_is_named() {
    let space = Space::new(&Description::embedded());
    let camera = space.clone().only(&["camera".to_string()]).unwrap();
    let active = camera.active.iter().filter(|&&a| a).count();
    assert!(
        active > 0 && active < space.len(),
        "camera alone: {active} of {} active",
        space.len()
    );
    assert!(camera.camera_active());
    let jaw = space.clone().only(&["jaw".to_string()]).unwrap();
    assert!(!jaw.camera_active());
    assert_eq!(jaw.active.iter().filter(|&&a| a).count(), 1);

    match space.only(&["brow_wiggle".to_string()]) {
        Err(CollectError::UnknownParameterGroup { group, anchors }) => {
            assert_eq!(group, "brow_wiggle");
            assert!(!anchors.is_empty());
        }
        Err(e) => panic!("expected UnknownParameterGroup, got {e}"),
        Ok(_) => panic!("an unknown parameter group was accepted"),
    }
}

#[test]
fn tissue_and_coupler_scales_move_only_their_own_fields() {
    // The two parameters a real robot's tissue and couplers need: each log-scale multiplies its
    // own stiffness and nothing else (the identifiability report reads their columns by name).
    let base = Description::embedded();
    let space = Space::new(&base);
    let names = space.names();
    let at = |n: &str| names.iter().position(|x| x == n).unwrap();
    let (tissue, coupler) = (
        at("tissue.log_foundation_scale"),
        at("sim.log_coupler_scale"),
    );
    let only_tissue = space.clone().only(&["tissue".to_string()]).unwrap();
    assert_eq!(
        only_tissue.active.iter().position(|&a| a),
        Some(tissue),
        "the tissue group selects the tissue scale"
    );
    let only_couplers = space.clone().only(&["couplers".to_string()]).unwrap();
    assert_eq!(only_couplers.active.iter().position(|&a| a), Some(coupler));

    let mut theta = space.initial();
    theta[tissue] = 2f64.ln();
    theta[coupler] = 0.5f64.ln();
    let d = space.apply(&theta);
    let b = space.apply(&space.initial());
    assert!((d.tissue.young_pa / b.tissue.young_pa - 2.0).abs() < 1e-12);
    assert_eq!(d.tissue.thickness_m, b.tissue.thickness_m);
    let (k0, k1) = (
        b.sim.coupler_n_per_m.unwrap(),
        d.sim.coupler_n_per_m.unwrap(),
    );
    assert!((k1 / k0 - 0.5).abs() < 1e-12);
    assert_eq!(d.silicone, b.silicone);
    assert_eq!(d.sim.jaw_kp, b.sim.jaw_kp);
    assert_eq!(d.anchors, b.anchors);
}

#[test]
fn one_refused_description_fails_only_its_own_simulation() {
    // The Jacobian's finite differences run as one batch. A step that puts two pads on one skin
    // vertex is refused by the generator; that must fail its own job only, so identify can take
    // that parameter's step backward instead of stopping.
    use facetwin_collect::identify::simulate::{Job, Simulator};
    let ok = Description::embedded().with_explicit_anchors();
    // The clash an out-of-family fit ran into: the mouth corner's two pads on one vertex.
    let mut clash = ok.clone();
    let at =
        |d: &Description, name: &str| d.anchors.iter().position(|a| a.actuator == name).unwrap();
    let uv = clash.anchors[at(&ok, "lip_corner_pull_l")].uv_m;
    let depress = at(&ok, "lip_corner_depress_l");
    clash.anchors[depress].uv_m = uv;
    let samples = vec![recorded(0)];
    let scratch =
        std::env::temp_dir().join(format!("facetwin-collect-each-{}", std::process::id()));
    let sim = Simulator {
        workers: 2,
        scratch: scratch.clone(),
    };
    let jobs = vec![
        Job {
            desc: ok.clone(),
            samples: &samples,
            starts: None,
            render_antialias: None,
        },
        Job {
            desc: clash,
            samples: &samples,
            starts: None,
            render_antialias: None,
        },
        Job {
            desc: ok,
            samples: &samples,
            starts: None,
            render_antialias: None,
        },
    ];
    let each = sim.run_each(&jobs, &|| {}).unwrap();
    assert!(each[0].is_ok() && each[2].is_ok());
    match &each[1] {
        Err(e) => assert!(e.to_string().contains("grip the same skin vertex"), "{e}"),
        Ok(_) => panic!("two pads on one skin vertex were simulated"),
    }
    // The batch as a whole still fails on it, for callers that need every job.
    assert!(sim.run(&jobs, &|| {}).is_err());
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn in_the_detectors_space_the_twin_against_itself_is_like_with_like_and_the_label_gap_is_measured()
{
    // The "robot" is the nominal twin itself, labelled by the detector as a real collection is.
    // Compared like with like (the twin's renders through the same detector), the base twin sits
    // on the robot's detected points; against its own exact vertex projections, the detector
    // sits a few pixels off: the label gap. Both must hold, or the fit compares unlike things.
    use facetwin_collect::generate::{self, GenConfig, ModelSource, RunOptions};
    use facetwin_collect::identify::detector_space::{self, LandmarkSpace};
    use facetwin_collect::identify::{self, Options, simulate};
    let dir = std::env::temp_dir().join(format!("facetwin-identify-det-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    generate::run(
        GenConfig::plain(256, 200),
        7,
        3,
        3,
        &ModelSource::Description(Box::new(Description::embedded())),
        &RunOptions {
            out: dir.clone(),
            workers: 1,
            resume: false,
            force: false,
            partition: (0, 1),
            rerun: None,
            cache_dir: facetwin_sim::default_cache_dir(),
        },
    )
    .unwrap();
    let frames = simulate::read_frames(&dir).unwrap();
    let exact_px: Vec<Vec<[f64; 2]>> = frames.iter().map(|r| r.px.clone()).collect();
    let det = detector_space::open_for(256).unwrap();
    let (robot, missed) = detector_space::relabel(&dir, &det, frames).unwrap();
    assert!(missed.is_empty(), "no face found in samples {missed:?}");
    assert_eq!(robot.len(), 3);
    for (r, exact) in robot.iter().zip(&exact_px) {
        let visible = r.visible.iter().filter(|&&v| v).count();
        assert_eq!(visible, detector_space::POINTS, "sample {}", r.index);
        // The detector's points are not the twin's exact ones, but they are on the same face.
        let moved: f64 = r.px[..detector_space::POINTS]
            .iter()
            .zip(exact)
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .sum::<f64>()
            / detector_space::POINTS as f64;
        assert!(
            moved > 0.1 && moved < 20.0,
            "sample {}: detector {moved:.2} px from the exact landmarks",
            r.index
        );
    }
    let space = Space::new(&Description::embedded())
        .only(&["camera".to_string()])
        .unwrap();
    let id = identify::identify(
        &space,
        &robot,
        &[],
        &Options {
            iterations: 0,
            workers: 1,
            checkpoint: None,
            scratch: dir.join("scratch"),
            quiet: true,
            landmarks: LandmarkSpace::Detector,
            antialias_samples: 0,
        },
    )
    .unwrap();
    let gap = id
        .label_gap
        .expect("the detector space measures the label gap");
    assert_eq!(gap.commands.samples, 3);
    assert!(
        gap.neutral.mean_px > 0.1 && gap.commands.mean_px > 0.1,
        "label gap {:.3} px at neutral, {:.3} px across commands",
        gap.neutral.mean_px,
        gap.commands.mean_px
    );
    assert!(
        id.fit_before.mean_px < 0.25 * gap.commands.mean_px,
        "the twin against itself through the detector: {:.3} px (label gap {:.3} px)",
        id.fit_before.mean_px,
        gap.commands.mean_px
    );
    let _ = std::fs::remove_dir_all(&dir);
}
