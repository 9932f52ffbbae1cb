//! One contract suite, generic over `FaceBus`, run unchanged against the mock, the serial bus over
//! an in-memory pipe to the emulator, and the serial bus over a pseudo-terminal to the emulator.
//! The MuJoCo twin (`TwinBus`, feature `sim`) runs the same suite.

mod common;

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS, actuator_by_name};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::calibration::LimitSource;
use facetwin_twin::profile::move_time_secs;
use facetwin_twin::{
    Calibration, CalibrationConfig, Command, FaceBus, Safe, SafetyConfig, SafetyEvent, StopMode,
    TwinError, calibrate,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT: f64 = 0.005;

fn idx(name: &str) -> usize {
    actuator_by_name(name).unwrap().index
}

fn describes_itself<B: FaceBus>(bus: &mut B) {
    let d = bus.describe();
    assert_eq!(d.actuators.len(), ACTUATOR_COUNT);
    assert_eq!(d.profile_limits.len(), ACTUATOR_COUNT);
    d.calibration.validate("describe").unwrap();
    assert!(!d.backend.is_empty());
    let s = bus.state();
    assert_eq!(s.actuators.len(), ACTUATOR_COUNT);
    // Starts at rest on neutral.
    for (a, n) in s.actuators.iter().zip(bus.calibration().neutral_command()) {
        assert!(
            (a.normalised - n).abs() < 1e-3,
            "{} at {} not neutral {}",
            a.spec().name,
            a.normalised,
            n
        );
    }
}

/// Command -> state follows within the profile's time, and not faster.
fn follows_within_profile_time<B: FaceBus>(bus: &mut B) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let narrow = idx(common::NARROW);
    for _round in 0..2 {
        let mut target = [0.0; ACTUATOR_COUNT];
        for (i, t) in target.iter_mut().enumerate() {
            *t = rng.random_range(0.1..0.9);
            if i == narrow {
                *t = rng.random_range(0.3..0.6); // inside the narrower stops
            }
        }
        let cal = bus.calibration().clone();
        let limits = bus.profile_limits().to_vec();
        let state = bus.state().clone();
        let goals: Vec<i32> = (0..ACTUATOR_COUNT)
            .map(|i| cal.normalised_to_steps(i, target[i]).unwrap())
            .collect();
        let t_move = (0..ACTUATOR_COUNT)
            .map(|i| move_time_secs(state.actuators[i].position_steps, goals[i], limits[i]))
            .fold(0.0, f64::max);
        assert!(t_move > 10.0 * DT, "move too short to test: {t_move}");
        bus.command(&Command::all(&target)).unwrap();
        let t0 = bus.time_secs();
        while bus.time_secs() - t0 < t_move - 2.0 * DT {
            bus.step(DT).unwrap();
        }
        assert!(
            bus.state().any_moving(),
            "finished before the profile allows"
        );
        while bus.time_secs() - t0 < t_move + DT {
            bus.step(DT).unwrap();
        }
        let s = bus.state();
        assert!(
            !s.any_moving(),
            "still moving after the profile time {t_move}"
        );
        for a in &s.actuators {
            assert!(
                (a.position_steps - goals[a.index]).abs() <= 1,
                "{}: {} vs goal {}",
                a.spec().name,
                a.position_steps,
                goals[a.index]
            );
            assert_eq!(a.goal_steps, goals[a.index]);
            assert!((a.normalised - target[a.index]).abs() < 2e-3);
            let si = a.position_steps as f64 * a.spec().si_per_step();
            assert!((a.position_si - si).abs() < 1e-12);
        }
        assert!((bus.time_secs() - t0 - (t_move + DT)).abs() < 2.0 * DT);
    }
}

fn subset_leaves_others<B: FaceBus>(bus: &mut B) {
    let before = bus.state().clone();
    bus.command(&Command::named(&[("jaw_open", 0.5), ("eyes_pan", 0.9)]).unwrap())
        .unwrap();
    assert!(run_until_settled(bus, DT, 5.0).unwrap());
    let s = bus.state();
    for a in &s.actuators {
        let name = a.spec().name;
        if name == "jaw_open" || name == "eyes_pan" {
            assert_ne!(a.position_steps, before.actuators[a.index].position_steps);
        } else {
            assert_eq!(
                a.position_steps, before.actuators[a.index].position_steps,
                "{name} moved"
            );
        }
    }
    assert!((s.by_name("eyes_pan").unwrap().normalised - 0.9).abs() < 2e-3);
    assert!(matches!(
        Command::named(&[("nose_wiggle", 0.5)]),
        Err(TwinError::UnknownActuator { .. })
    ));
}

fn clamps_to_calibrated_range<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    let r = safe
        .command(
            &Command::named(&[("eyes_pan", 1.7), ("lower_lids", -0.3), ("eyes_tilt", 0.4)])
                .unwrap(),
        )
        .unwrap();
    let names: Vec<&str> = r.clamped.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["eyes_pan", "lower_lids"]);
    assert_eq!((r.clamped[0].requested, r.clamped[0].applied), (1.7, 1.0));
    assert_eq!((r.clamped[1].requested, r.clamped[1].applied), (-0.3, 0.0));
    let arrival = r.arrival_secs.unwrap();
    assert!(arrival > 0.0);
    // Keep the command stream alive (watchdog) until the predicted arrival.
    let t0 = safe.time_secs();
    while safe.time_secs() - t0 < arrival + 2.0 * DT {
        safe.step(DT).unwrap();
    }
    let s = safe.state();
    assert!(!s.any_moving());
    assert!((s.by_name("eyes_pan").unwrap().normalised - 1.0).abs() < 1e-3);
    assert!(s.by_name("lower_lids").unwrap().normalised.abs() < 1e-3);
    assert!((s.by_name("eyes_tilt").unwrap().normalised - 0.4).abs() < 2e-3);
}

fn nan_and_inf_rejected<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    let goals_before: Vec<i32> = safe
        .state()
        .actuators
        .iter()
        .map(|a| a.goal_steps)
        .collect();
    let mut a = [0.5; ACTUATOR_COUNT];
    a[idx("lip_press")] = f64::NAN;
    match safe.command(&Command::all(&a)) {
        Err(TwinError::NotFinite { name, id, .. }) => assert_eq!((name, id), ("lip_press", 23)),
        other => panic!("NaN accepted: {other:?}"),
    }
    a[idx("lip_press")] = 0.5;
    a[idx("neck_roll")] = f64::INFINITY;
    let e = safe.command(&Command::all(&a)).unwrap_err();
    assert!(e.to_string().contains("neck_roll"), "{e}");
    safe.step(DT).unwrap();
    let goals_after: Vec<i32> = safe
        .state()
        .actuators
        .iter()
        .map(|a| a.goal_steps)
        .collect();
    assert_eq!(
        goals_before, goals_after,
        "a rejected command changed goals"
    );
}

/// The watchdog guards the host going silent, not a move: a traverse longer than the timeout
/// (0.85 s against 0.5 s) arrives undisturbed; the face goes neutral only once it has rested
/// without a new command for the timeout.
fn watchdog_goes_neutral<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    assert_eq!(safe.config().watchdog_timeout_secs, Some(0.5));
    // A full neck traverse at half the rated profile: 0.85 s.
    let slow: Vec<_> = safe
        .profile_limits()
        .iter()
        .map(|l| l.scaled(0.5))
        .collect();
    safe.set_profile_limits(&slow).unwrap();
    let pitch = idx("neck_pitch");
    safe.command(&Command::single(pitch, 0.0).unwrap()).unwrap();
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    let r = safe.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    let arrival = r.arrival_secs.unwrap();
    assert!((arrival - 0.85).abs() < 0.02, "traverse takes {arrival} s");
    let t0 = safe.time_secs();
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    assert!(safe.events().is_empty(), "{:?}", safe.events());
    assert!((safe.state().actuators[pitch].normalised - 1.0).abs() < 2e-3);
    // Now silent: nothing until 0.5 s after the move ended, then neutral.
    while safe.time_secs() - t0 < arrival + 0.45 {
        safe.step(DT).unwrap();
    }
    assert!(!safe.watchdog_tripped(), "fired early");
    while safe.time_secs() - t0 < arrival + 0.55 {
        safe.step(DT).unwrap();
    }
    assert!(safe.watchdog_tripped());
    match safe.events() {
        [
            SafetyEvent::WatchdogNeutral {
                at_secs,
                silent_for_secs,
            },
        ] => {
            let after_arrival = at_secs - t0 - arrival;
            eprintln!(
                "watchdog fired {after_arrival:.3} s after the move ended (silent {silent_for_secs:.3} s)"
            );
            assert!(
                after_arrival > 0.5 && after_arrival <= 0.5 + 3.0 * DT,
                "{after_arrival}"
            );
        }
        other => panic!("expected one watchdog event, got {other:?}"),
    }
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    let neutral = safe.calibration().neutral_command();
    for a in &safe.state().actuators {
        assert!(
            (a.normalised - neutral[a.index]).abs() < 2e-3,
            "{} not neutral",
            a.spec().name
        );
    }
    safe.command(&Command::named(&[("jaw_open", 0.4)]).unwrap())
        .unwrap();
    assert!(!safe.watchdog_tripped());
}

/// An actuator held short of its goal (here by the narrow mechanical stop inside its calibrated
/// range) is a stall of its own: reported, held where it is, and not mistaken for the watchdog.
fn stall_is_reported_and_held<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    let n = idx(common::NARROW);
    safe.command(&Command::single(n, 1.0).unwrap()).unwrap(); // the stop is at 0.4 rad < 0.6
    for _ in 0..100 {
        safe.step(DT).unwrap();
    }
    let stalls: Vec<_> = safe
        .events()
        .iter()
        .filter(|e| matches!(e, SafetyEvent::Stall { .. }))
        .collect();
    match stalls.as_slice() {
        [
            SafetyEvent::Stall {
                index,
                name,
                goal_normalised,
                position_normalised,
                ..
            },
        ] => {
            assert_eq!((*index, *name), (n, common::NARROW));
            assert!((goal_normalised - 1.0).abs() < 1e-6);
            assert!(*position_normalised < 0.9);
        }
        other => panic!("expected one stall of {}, got {other:?}", common::NARROW),
    }
    assert!(
        !safe
            .events()
            .iter()
            .any(|e| matches!(e, SafetyEvent::WatchdogNeutral { .. })),
        "{:?}",
        safe.events()
    );
    assert_eq!(safe.stalled(), vec![n]);
    // Held where it stopped: the goal is no longer beyond the stop.
    let a = safe.state().actuators[n];
    assert!((a.goal_steps - a.position_steps).abs() <= 2, "{a:?}");
    assert!(!a.moving);
}

/// An antagonistic pair commanded to both be at maximum is scaled to its budget, and reported.
fn coupling_limits_are_enforced<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    let r = safe
        .command(&Command::named(&[("brow_lower_l", 1.0), ("brow_inner_raise_l", 1.0)]).unwrap())
        .unwrap();
    assert_eq!(r.clamped.len(), 2, "{:?}", r.clamped);
    assert!(
        r.clamped.iter().all(|c| c.rule.contains("antagonistic")),
        "{:?}",
        r.clamped
    );
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    let s = safe.state();
    let sum = s.by_name("brow_lower_l").unwrap().normalised
        + s.by_name("brow_inner_raise_l").unwrap().normalised;
    assert!(sum <= 1.0 + 2e-3, "pair at {sum}");
}

fn emergency_stop_latches<B: FaceBus>(bus: &mut B) {
    let mut safe = Safe::new(
        &mut *bus,
        SafetyConfig {
            watchdog_timeout_secs: None,
            ..SafetyConfig::default()
        },
    )
    .unwrap();
    safe.command(&Command::named(&[("neck_pitch", 1.0)]).unwrap())
        .unwrap();
    for _ in 0..20 {
        safe.step(DT).unwrap();
    }
    let v = safe
        .state()
        .by_name("neck_pitch")
        .unwrap()
        .velocity_si_per_s;
    assert!(v > 0.0, "neck should be moving");
    safe.emergency_stop("test").unwrap();
    assert!(matches!(
        safe.command(&Command::named(&[("neck_pitch", 0.0)]).unwrap()),
        Err(TwinError::EmergencyStop { .. })
    ));
    assert!(matches!(safe.home(), Err(TwinError::EmergencyStop { .. })));
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    let held = safe.state().by_name("neck_pitch").unwrap().normalised;
    assert!(
        held < 0.99,
        "hold should stop short of the old goal, at {held}"
    );
    for _ in 0..20 {
        safe.step(DT).unwrap();
    }
    assert_eq!(
        safe.state().by_name("neck_pitch").unwrap().normalised,
        held,
        "still latched: must not move"
    );
    safe.reset_emergency_stop();
    safe.command(&Command::named(&[("neck_pitch", 0.5)]).unwrap())
        .unwrap();
    assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
    assert!((safe.state().by_name("neck_pitch").unwrap().normalised - 0.5).abs() < 2e-3);
}

fn stop_modes<B: FaceBus>(bus: &mut B) {
    bus.command(&Command::named(&[("upper_lids", 1.0)]).unwrap())
        .unwrap();
    for _ in 0..8 {
        bus.step(DT).unwrap();
    }
    bus.stop(StopMode::Hold).unwrap();
    assert!(run_until_settled(bus, DT, 2.0).unwrap());
    let lids = bus.state().by_name("upper_lids").unwrap().normalised;
    assert!(lids > 0.0 && lids < 1.0, "hold at {lids}");
    bus.stop(StopMode::Neutral).unwrap();
    assert!(run_until_settled(bus, DT, 2.0).unwrap());
    assert!(bus.state().by_name("upper_lids").unwrap().normalised.abs() < 1e-3);
}

fn calibration_round_trip<B: FaceBus>(bus: &mut B, tag: &str) {
    let jaw = idx(common::NARROW);
    let tilt = idx("eyes_tilt");
    let only = vec![
        jaw,
        idx("eyes_pan"),
        tilt,
        idx("brow_inner_raise_l"),
        idx("jaw_open"),
    ];
    let mut cfg = CalibrationConfig {
        only: Some(only.clone()),
        ..CalibrationConfig::default()
    };
    cfg.stops_si[tilt] = Some((-0.2, 0.2)); // configured stop inside the mechanical range
    let mut safe = Safe::new(&mut *bus, SafetyConfig::default()).unwrap();
    let cal = calibrate(&mut safe, &cfg, "pengrui-test", "2026-12-12").unwrap();
    assert_eq!(
        (cal.robot_id.as_str(), cal.date.as_str()),
        ("pengrui-test", "2026-12-12")
    );
    let j = &cal.actuators[jaw];
    let tol = 3.0 * ACTUATORS[jaw].si_per_step();
    assert_eq!(
        (j.min_source, j.max_source),
        (LimitSource::Feedback, LimitSource::Feedback)
    );
    assert!(
        (j.min_si - common::NARROW_STOPS_RAD.0).abs() < tol
            && (j.max_si - common::NARROW_STOPS_RAD.1).abs() < tol,
        "{j:?}"
    );
    let t = &cal.actuators[tilt];
    assert_eq!(
        (t.min_source, t.max_source),
        (LimitSource::ConfiguredStop, LimitSource::ConfiguredStop)
    );
    assert!(
        (t.min_si + 0.2).abs() < tol && (t.max_si - 0.2).abs() < tol,
        "{t:?}"
    );
    let b = &cal.actuators[idx("brow_inner_raise_l")];
    assert_eq!((b.min_steps, b.max_source), (0, LimitSource::Feedback));
    let spec = &ACTUATORS[b.node_id as usize - 1];
    assert!((b.max_si - spec.max_si).abs() < 3.0 * spec.si_per_step());
    // Untouched actuators keep the nominal calibration.
    assert_eq!(
        cal.actuators[idx("lip_press")],
        Calibration::nominal().actuators[idx("lip_press")]
    );
    // File round trip.
    let path = common::temp_path(tag);
    cal.save(&path).unwrap();
    let loaded = Calibration::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(loaded, cal);
    assert_eq!(safe.calibration(), &cal, "calibrate installs the result");
    // Normalisation comes from the file: 0 and 1 reach the found stops.
    safe.set_calibration(loaded).unwrap();
    for (v, want) in [
        (0.0, common::NARROW_STOPS_RAD.0),
        (1.0, common::NARROW_STOPS_RAD.1),
    ] {
        safe.command(&Command::single(jaw, v).unwrap()).unwrap();
        assert!(run_until_settled(&mut safe, DT, 5.0).unwrap());
        let a = safe.state().actuators[jaw];
        assert!(
            (a.position_si - want).abs() < tol,
            "jaw at {} want {want}",
            a.position_si
        );
        assert!((a.normalised - v).abs() < 1e-3);
    }
}

macro_rules! contract {
    ($backend:ident, $make:expr) => {
        mod $backend {
            use super::*;
            #[test]
            fn describes_itself() {
                let mut r = $make;
                super::describes_itself(&mut r.bus);
            }
            #[test]
            fn follows_within_profile_time() {
                let mut r = $make;
                super::follows_within_profile_time(&mut r.bus);
            }
            #[test]
            fn subset_leaves_others() {
                let mut r = $make;
                super::subset_leaves_others(&mut r.bus);
            }
            #[test]
            fn clamps_to_calibrated_range() {
                let mut r = $make;
                super::clamps_to_calibrated_range(&mut r.bus);
            }
            #[test]
            fn nan_and_inf_rejected() {
                let mut r = $make;
                super::nan_and_inf_rejected(&mut r.bus);
            }
            #[test]
            fn watchdog_goes_neutral() {
                let mut r = $make;
                super::watchdog_goes_neutral(&mut r.bus);
            }
            #[test]
            fn stall_is_reported_and_held() {
                let mut r = $make;
                super::stall_is_reported_and_held(&mut r.bus);
            }
            #[test]
            fn coupling_limits_are_enforced() {
                let mut r = $make;
                super::coupling_limits_are_enforced(&mut r.bus);
            }
            #[test]
            fn emergency_stop_latches() {
                let mut r = $make;
                super::emergency_stop_latches(&mut r.bus);
            }
            #[test]
            fn stop_modes() {
                let mut r = $make;
                super::stop_modes(&mut r.bus);
            }
            #[test]
            fn calibration_round_trip() {
                let mut r = $make;
                super::calibration_round_trip(&mut r.bus, stringify!($backend));
            }
        }
    };
}

contract!(
    mock,
    common::Rig {
        bus: common::mock(),
        emu: None
    }
);
contract!(
    serial_mem_pipe,
    common::serial_mem_with(common::contract_config())
);
contract!(
    serial_pty,
    common::serial_pty_with(common::contract_config())
);
#[cfg(feature = "sim")]
contract!(
    twin,
    common::Rig {
        bus: common::twin(),
        emu: None
    }
);

#[test]
fn full_calibration_on_mock_finds_every_stop() {
    let mut bus = common::mock();
    let cal = calibrate(
        &mut bus,
        &CalibrationConfig::default(),
        "pengrui-01",
        "2026-12-12",
    )
    .unwrap();
    for (c, (i, (lo, hi))) in cal.actuators.iter().zip(common::hard_stops()) {
        let s = ACTUATORS[i].si_per_step();
        assert_eq!(c.min_source, LimitSource::Feedback, "{}", c.name);
        assert_eq!(c.max_source, LimitSource::Feedback, "{}", c.name);
        assert!(
            (c.min_si - lo).abs() <= 2.0 * s && (c.max_si - hi).abs() <= 2.0 * s,
            "{c:?}"
        );
    }
}
