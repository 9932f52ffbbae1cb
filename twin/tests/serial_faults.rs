//! Faults on the serial bus: CRC errors (retried), silent nodes, garbage, hardware errors, the
//! emulator dying or hanging mid-cycle (a clear, bounded error, never a hang), reconnecting.

mod common;

use std::time::{Duration, Instant};

use facetwin_twin::dxl::FrameError;
use facetwin_twin::emulator::{EmulatorClock, spawn_emulator};
use facetwin_twin::port::{FdPort, mem_pipe};
use facetwin_twin::{Command, FaceBus, Safe, SafetyConfig, SerialBus, SerialBusConfig, TwinError};

const DT: f64 = 0.005;

/// Commands one actuator, runs 100 control cycles, and checks it arrived (within 2e-3).
fn drive_to<B: FaceBus>(bus: &mut B, name: &str, value: f64) {
    bus.command(&Command::named(&[(name, value)]).unwrap())
        .unwrap();
    for _ in 0..100 {
        bus.step(DT).unwrap();
    }
    let got = bus.state().by_name(name).unwrap().normalised;
    assert!((got - value).abs() < 2e-3, "{name}: {got} vs {value}");
}

#[test]
fn single_crc_error_is_retried() {
    let mut r = common::serial_mem();
    r.emu.as_ref().unwrap().faults().corrupt_crc.push((5, 1));
    r.bus.step(DT).unwrap();
    assert_eq!(r.bus.stats().retries, 1);
    r.bus.step(DT).unwrap();
}

#[test]
fn persistent_crc_error_names_the_node() {
    let mut r = common::serial_mem();
    r.emu
        .as_ref()
        .unwrap()
        .faults()
        .corrupt_crc
        .push((5, u32::MAX));
    match r.bus.step(DT) {
        Err(TwinError::Frame {
            source:
                FrameError::BadCrc {
                    id: 5,
                    expected,
                    got,
                },
            ..
        }) => assert_ne!(expected, got),
        other => panic!("expected a CRC error from id 5, got {other:?}"),
    }
    r.emu.as_ref().unwrap().faults().corrupt_crc.clear();
    r.bus.step(DT).unwrap(); // recovers by itself
}

#[test]
fn silent_node_times_out_with_its_id_in_bounded_time() {
    let mut r = common::serial_mem();
    r.emu.as_ref().unwrap().faults().silent.push(7);
    let t = Instant::now();
    let e = r.bus.step(DT).unwrap_err();
    let waited = t.elapsed();
    match &e {
        TwinError::NoReply {
            id, name, answered, ..
        } => assert_eq!((*id, *name, *answered), (7, "nasolabial_l", 8)),
        other => panic!("expected timeout, got {other:?}"),
    }
    assert!(e.to_string().contains("id 7"), "{e}");
    let cfg = SerialBusConfig::lockstep();
    assert!(
        waited
            < (cfg.status_timeout + cfg.drain_quiet * 2) * (cfg.retries + 1)
                + Duration::from_millis(200),
        "{waited:?}"
    );
}

#[test]
fn garbage_on_the_line_is_skipped() {
    let mut r = common::serial_mem();
    r.emu.as_ref().unwrap().faults().garbage_before_replies = true;
    drive_to(&mut r.bus, "jaw_open", 0.7);
    assert_eq!(r.bus.stats().retries, 0);
}

#[test]
fn hardware_error_is_typed_latches_estop_and_clears_on_reboot() {
    let r = common::serial_mem();
    let emu = r.emu;
    let mut safe = Safe::new(r.bus, SafetyConfig::default()).unwrap();
    emu.as_ref()
        .unwrap()
        .faults()
        .hardware_error
        .push((12, 0x20));
    match safe.step(DT) {
        Err(TwinError::Hardware {
            id: 12,
            name: "lip_corner_pull_r",
            bits: 0x20,
        }) => {}
        other => panic!("expected hardware error of id 12, got {other:?}"),
    }
    assert!(safe.emergency_stopped().is_some());
    assert!(safe.state().actuators[11].fault.is_some());
    assert!(matches!(
        safe.command(&Command::named(&[("jaw_open", 0.5)]).unwrap()),
        Err(TwinError::EmergencyStop { .. })
    ));
    safe.inner_mut().reboot(12).unwrap();
    safe.step(DT).unwrap();
    assert!(safe.state().actuators[11].fault.is_none());
    safe.reset_emergency_stop();
    safe.command(&Command::named(&[("jaw_open", 0.5)]).unwrap())
        .unwrap();
    safe.step(DT).unwrap();
}

#[test]
fn emulator_killed_mid_cycle_gives_port_gone_then_reconnect_works() {
    let mut r = common::serial_mem();
    r.bus.step(DT).unwrap();
    r.emu.as_ref().unwrap().faults().die_after_replies = Some(10); // dies after node 10 of the sync read
    let t = Instant::now();
    let e = r.bus.step(DT).unwrap_err();
    assert!(matches!(e, TwinError::PortGone { .. }), "{e:?}");
    assert!(t.elapsed() < Duration::from_millis(500));
    assert!(!r.bus.connected());
    assert!(
        matches!(r.bus.step(DT), Err(TwinError::PortGone { .. })),
        "stays gone, fast"
    );
    // A new emulator on a new pipe: reconnect without restarting.
    let (host, dev) = mem_pipe();
    let emu2 = spawn_emulator(dev, common::actuators(), EmulatorClock::Lockstep);
    r.bus.reconnect_with(host).unwrap();
    drive_to(&mut r.bus, "eyes_pan", 0.2);
    drop(emu2);
}

#[test]
fn emulator_killed_mid_cycle_over_pty() {
    let mut r = common::serial_pty();
    r.bus.step(DT).unwrap();
    r.emu.as_ref().unwrap().faults().die_after_replies = Some(17);
    let t = Instant::now();
    let e = r.bus.step(DT).unwrap_err();
    assert!(matches!(e, TwinError::PortGone { .. }), "{e:?}");
    assert!(t.elapsed() < Duration::from_millis(500));
    // The slave path is gone with the master: reconnect reports it, typed, instead of hanging.
    let e = r.bus.reconnect().unwrap_err();
    assert!(
        matches!(
            e,
            TwinError::PortGone { .. } | TwinError::Io { .. } | TwinError::Timeout { .. }
        ),
        "{e:?}"
    );
}

#[test]
fn emulator_hanging_mid_cycle_times_out() {
    let mut r = common::serial_pty();
    r.emu.as_ref().unwrap().faults().hang_after_replies = Some(3);
    let t = Instant::now();
    // First attempt: ids 1-3 answer, 4 times out; the retries then find the device silent from id 1.
    match r.bus.step(DT) {
        Err(TwinError::Timeout {
            id: 1, received: 0, ..
        }) => {}
        other => panic!("expected a timeout on id 1 after retries, got {other:?}"),
    }
    assert_eq!(r.bus.stats().retries, 2);
    assert!(t.elapsed() < Duration::from_millis(500));
}

#[test]
fn nobody_on_the_line() {
    let (host, _dev) = mem_pipe();
    let t = Instant::now();
    match SerialBus::open(host, SerialBusConfig::lockstep()) {
        Err(TwinError::Timeout { id: 1, .. }) => {}
        Err(other) => panic!("expected a timeout on id 1, got {other:?}"),
        Ok(_) => panic!("opened a bus with no device"),
    }
    assert!(t.elapsed() < Duration::from_millis(500));
    let (host, dev) = mem_pipe();
    drop(dev);
    assert!(matches!(
        SerialBus::open(host, SerialBusConfig::lockstep()),
        Err(TwinError::PortGone { .. })
    ));
    assert!(matches!(
        FdPort::open_serial("/dev/does-not-exist-facetwin", 1_000_000),
        Err(TwinError::PortGone { .. })
    ));
}

#[test]
fn device_clock_mode_reads_the_realtime_tick() {
    let (host, dev) = mem_pipe();
    let _emu = spawn_emulator(dev, common::actuators(), EmulatorClock::Wall);
    let cfg = SerialBusConfig {
        clock: facetwin_twin::SerialClock::Device,
        ..SerialBusConfig::default()
    };
    let mut bus = SerialBus::open(host, cfg).unwrap();
    let t0 = bus.time_secs();
    let wall = Instant::now();
    while wall.elapsed() < Duration::from_millis(60) {
        bus.step(DT).unwrap();
    }
    let dt = bus.time_secs() - t0;
    assert!(
        dt > 0.03 && dt < 1.0,
        "device clock advanced {dt} s in 60 ms of wall time"
    );
}
