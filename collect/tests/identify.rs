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
