//! TwinBus-specific behaviour beyond the shared contract: the steppers really drive the MuJoCo
//! model, and the simulation clock follows the bus clock.
#![cfg(feature = "sim")]

mod common;

use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_sim::SettleOptions;
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{Command, FaceBus};

#[test]
fn steppers_drive_the_simulated_linkages_and_clocks_agree() {
    let mut bus = common::twin();
    let jaw = actuator_by_name("jaw_open").unwrap().index;
    let brow = actuator_by_name("brow_inner_raise_l").unwrap().index;
    let before = bus.sim().skin_vertices();
    bus.command(&Command::indexed(&[(jaw, 0.8), (brow, 1.0)]).unwrap())
        .unwrap();
    assert!(run_until_settled(&mut bus, 0.01, 5.0).unwrap());
    // Let the skin come to rest behind the steppers.
    for _ in 0..100 {
        bus.step(0.01).unwrap();
    }
    let sim_dt = bus.sim().model().ffi().opt.timestep;
    assert!(
        (bus.sim().time_secs() - bus.time_secs()).abs() <= sim_dt,
        "sim {} vs bus {}",
        bus.sim().time_secs(),
        bus.time_secs()
    );
    let reached = bus.sim().actuator_positions_si();
    for (i, want) in [
        (jaw, ACTUATORS[jaw].to_si(0.8)),
        (brow, ACTUATORS[brow].to_si(1.0)),
    ] {
        let span = (ACTUATORS[i].max_si - ACTUATORS[i].min_si).abs();
        // The linkages are stiff position servos, not rigid: under skin load they stop short. With
        // pads that hold a patch of a 6 mm skin the brow rod stops 11 % short here, more than a
        // lead-screw stepper would (docs/face-mechanism.md, "Known defects").
        assert!(
            (reached[i] - want).abs() < 0.15 * span,
            "{}: reached {} want {}",
            ACTUATORS[i].name,
            reached[i],
            want
        );
    }
    let moved = before
        .iter()
        .zip(bus.sim().skin_vertices())
        .map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    assert!(moved > 0.005, "skin moved only {moved} m");
}

#[test]
fn settle_at_goals_reaches_the_same_actuator_pose_as_the_profile() {
    let mut a = common::twin();
    let mut b = common::twin();
    let cmd = Command::named(&[
        ("lip_corner_pull_l", 0.9),
        ("jaw_open", 0.5),
        ("eyes_pan", 0.2),
    ])
    .unwrap();
    a.command(&cmd).unwrap();
    b.command(&cmd).unwrap();
    assert!(run_until_settled(&mut a, 0.01, 5.0).unwrap());
    let report = b
        .settle_at_goals(&SettleOptions {
            max_steps: 400,
            ..SettleOptions::default()
        })
        .unwrap();
    assert!(report.settled);
    assert_eq!(
        a.state()
            .actuators
            .iter()
            .map(|s| s.position_steps)
            .collect::<Vec<_>>(),
        b.state()
            .actuators
            .iter()
            .map(|s| s.position_steps)
            .collect::<Vec<_>>()
    );
    assert!(
        b.time_secs() >= b.sim().time_secs() - 1e-9,
        "bus clock catches up with the simulation"
    );
}
