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
        },
        Job {
            desc: clash,
            samples: &samples,
            starts: None,
        },
        Job {
            desc: ok,
            samples: &samples,
            starts: None,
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
