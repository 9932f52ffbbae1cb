//! The warm start changes where a settle starts, never where it ends: a face settled from the
//! predicted equilibrium is the face settled from neutral, within the convergence criterion.

use std::path::PathBuf;

use facetwin_mjcf::actuators::{FACIAL_COUNT, neutral_command};
use facetwin_sim::{EquilibriumPredictor, FaceSim, SettleOptions};
use rand::{Rng, SeedableRng};

fn model_path() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from)
        .join("../mjcf/generated/pengrui.xml")
}

fn worst_m(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn warm_started_settle_lands_on_the_same_face_in_fewer_steps() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let opts = SettleOptions::default();
    let facial: Vec<usize> = (0..FACIAL_COUNT).collect();
    let predictor = EquilibriumPredictor::fit(&mut sim, &facial, 120, 1, &opts).unwrap();
    let neutral = sim.save_state();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let (mut cold_steps, mut warm_steps, mut worst) = (0, 0, Vec::new());
    for _ in 0..30 {
        let mut a = neutral_command();
        for x in a.iter_mut().take(FACIAL_COUNT) {
            *x = rng.random();
        }
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        let cold = sim.settle(&opts).unwrap();
        assert!(cold.settled);
        let cold_face = sim.skin_vertices();
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        assert!(
            sim.warm_start(&predictor).unwrap(),
            "a facial command is covered"
        );
        let warm = sim.settle(&opts).unwrap();
        assert!(warm.settled);
        cold_steps += cold.steps;
        warm_steps += warm.steps;
        worst.push(worst_m(&cold_face, &sim.skin_vertices()));
    }
    worst.sort_by(f64::total_cmp);
    let p90 = worst[worst.len() * 9 / 10 - 1];
    assert!(
        p90 <= 0.0002,
        "warm-started faces differ from cold ones by {:.3} mm (p90 worst vertex)",
        p90 * 1e3
    );
    assert!(
        warm_steps * 4 < cold_steps * 3,
        "warm start took {warm_steps} steps against {cold_steps} cold"
    );
}

#[test]
fn warm_start_declines_commands_it_was_not_fitted_on() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let brows = [0usize, 1, 2, 3];
    let predictor =
        EquilibriumPredictor::fit(&mut sim, &brows, 16, 1, &SettleOptions::default()).unwrap();
    let mut a = neutral_command();
    a[10] = 0.5; // lip_corner_pull_l: not among the fitted actuators
    sim.set_command(&a).unwrap();
    assert!(!sim.warm_start(&predictor).unwrap());
}

/// `defer_forward` only skips recomputing derived quantities that the next step recomputes: the
/// settled state is the same to the bit, and a read after `sync` sees the current state.
#[test]
fn deferred_forward_settles_to_the_same_bits() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let opts = SettleOptions::default();
    let facial: Vec<usize> = (0..FACIAL_COUNT).collect();
    let predictor = EquilibriumPredictor::fit(&mut sim, &facial, 90, 2, &opts).unwrap();
    sim.settle(&opts).unwrap();
    let neutral = sim.save_state();
    sim.restore_state(&neutral).unwrap();
    let neutral_face = sim.skin_vertices();
    let mut a = neutral_command();
    for (k, x) in a.iter_mut().take(FACIAL_COUNT).enumerate() {
        *x = (k as f64 * 0.37).fract();
    }
    let mut run = |defer: bool| {
        if defer {
            sim.defer_forward();
        }
        sim.restore_state(&neutral).unwrap();
        sim.set_command(&a).unwrap();
        sim.warm_start(&predictor).unwrap();
        let r = sim.settle(&opts).unwrap();
        (r.steps, sim.positions().to_vec(), sim.skin_vertices())
    };
    let plain = run(false);
    let deferred = run(true);
    assert_eq!(plain.0, deferred.0, "steps");
    assert!(
        plain
            .1
            .iter()
            .zip(&deferred.1)
            .all(|(p, q)| p.to_bits() == q.to_bits()),
        "positions differ"
    );
    assert!(plain.2 == deferred.2, "skin vertices differ");
    // Deferred, then synced without a step: the reads are of the restored state, not the settled one.
    sim.defer_forward();
    sim.restore_state(&neutral).unwrap();
    sim.sync();
    assert!(
        sim.skin_vertices() == neutral_face,
        "after sync the skin is not the restored one"
    );
}

/// `generate` fits its predictor once, its settles shared among the workers: the fit must be the
/// one a single simulation makes, or datasets would depend on the number of workers.
#[test]
fn fit_shared_among_threads_is_the_single_thread_fit() {
    let brows = [0usize, 1, 2, 3];
    let opts = SettleOptions::default();
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let one = EquilibriumPredictor::fit(&mut sim, &brows, 17, 4, &opts).unwrap();
    let three = EquilibriumPredictor::fit_parallel(&model_path(), 3, &brows, 17, 4, &opts).unwrap();
    assert!(
        one.to_bytes() == three.to_bytes(),
        "thread count changed the fit"
    );
    let other_seed =
        EquilibriumPredictor::fit_parallel(&model_path(), 2, &brows, 17, 5, &opts).unwrap();
    assert!(one.to_bytes() != other_seed.to_bytes());
}

#[test]
fn positions_matched_by_name_are_the_positions_copied() {
    let mut sim = FaceSim::load(&model_path()).unwrap();
    let names = sim.position_names();
    assert_eq!(names.len(), sim.positions().len());
    let mut unique = names.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), names.len(), "position names repeat");
    let mut a = neutral_command();
    for (k, x) in a.iter_mut().take(FACIAL_COUNT).enumerate() {
        *x = 0.2 + 0.6 * (k as f64 * 0.37).sin().abs();
    }
    sim.set_command(&a).unwrap();
    assert!(sim.settle(&SettleOptions::default()).unwrap().settled);
    let settled = sim.positions().to_vec();
    // Given in another order, with one position missing: the rest lands where it was.
    let mut given: Vec<(String, f64)> = names.iter().cloned().zip(settled.clone()).collect();
    given.reverse();
    let (dropped, _) = given.remove(3);
    let (n, q): (Vec<String>, Vec<f64>) = given.into_iter().unzip();
    sim.reset();
    let before = sim.positions().to_vec();
    assert_eq!(
        sim.set_positions_at_rest_matched(&n, &q).unwrap(),
        names.len() - 1
    );
    for (i, name) in names.iter().enumerate() {
        let want = if *name == dropped {
            before[i]
        } else {
            settled[i]
        };
        assert_eq!(sim.positions()[i].to_bits(), want.to_bits(), "{name}");
    }
    assert_eq!(sim.max_speed(), 0.0);
}
