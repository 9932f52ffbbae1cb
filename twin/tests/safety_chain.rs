//! The safety chain end to end against the in-process emulator: faults escalate to the emergency
//! stop and the robot reaches its safe state; goals are clamped at the wire; the devices' position
//! limits and bus watchdog are set and enforced; a host that goes silent or dies leaves its motors
//! stopped within the bus watchdog time; a failed calibration sweep returns the actuator first.

mod common;

use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::dxl::control_table as ct;
use facetwin_twin::dxl::framing::BROADCAST_ID;
use facetwin_twin::dxl::instructions as ins;
use facetwin_twin::emulator::{
    DeviceEvent, DeviceSnapshot, EmulatorClock, EmulatorHandle, FaultPlan, KinematicActuators,
    spawn_emulator,
};
use facetwin_twin::port::{MemPort, Port, mem_pipe};
use facetwin_twin::{
    BusState, Calibration, CalibrationConfig, Command, CommandReport, FaceBus, MockBus, Safe,
    SafetyConfig, SafetyEvent, SerialBus, SerialBusConfig, SerialClock, StopMode, TwinError,
    calibrate,
};

const DT: f64 = 0.005;

fn idx(name: &str) -> usize {
    actuator_by_name(name).unwrap().index
}

fn lockstep(watchdog_ms: u64) -> SerialBusConfig {
    SerialBusConfig {
        bus_watchdog: Some(Duration::from_millis(watchdog_ms)),
        ..common::contract_config()
    }
}

fn rig_with(
    actuators: KinematicActuators,
    clock: EmulatorClock,
    cfg: SerialBusConfig,
) -> (SerialBus<MemPort>, EmulatorHandle) {
    let (host, dev) = mem_pipe();
    let emu = spawn_emulator(dev, actuators, clock);
    let bus = SerialBus::open(host, cfg).expect("open serial bus");
    (bus, emu)
}

/// Waits (wall time, bounded) until the device shows `pred`; returns the snapshot and the wait.
fn wait_device(
    emu: &EmulatorHandle,
    within: Duration,
    pred: impl Fn(&DeviceSnapshot) -> bool,
) -> (DeviceSnapshot, Duration) {
    let t = Instant::now();
    loop {
        let s = emu.snapshot();
        if pred(&s) || t.elapsed() > within {
            return (s, t.elapsed());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn watchdog_trips(s: &DeviceSnapshot) -> usize {
    s.events
        .iter()
        .filter(|e| matches!(e, DeviceEvent::BusWatchdog { .. }))
        .count()
}

#[test]
fn goals_from_received_bytes_are_clamped_at_connect_and_hold() {
    // The jaw rests beyond its calibrated maximum when the host connects (no hard stops here).
    let jaw = idx("jaw_open");
    let mut act = KinematicActuators::new();
    let cal = Calibration::nominal();
    let (lo, hi) = cal.range_steps(jaw).unwrap();
    act.bank_mut().set_goal(jaw, hi + 500);
    act.bank_mut().jump_to_goals();
    let (mut bus, _emu) = rig_with(act, EmulatorClock::Lockstep, lockstep(500));
    assert_eq!(bus.state().actuators[jaw].position_steps, hi + 500);
    assert_eq!(
        bus.goals_steps()[jaw],
        hi,
        "init took the present position unclamped"
    );
    // A hold computed from received position and velocity is clamped too.
    bus.stop(StopMode::Hold).unwrap();
    assert!((lo..=hi).contains(&bus.goals_steps()[jaw]));
    assert_eq!(bus.state().actuators[jaw].goal_steps, hi);
}

#[test]
fn any_commanded_value_is_clamped_at_the_wire_and_nan_refused() {
    let (mut bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let pan = idx("eyes_pan");
    let (lo, hi) = bus.calibration().range_steps(pan).unwrap();
    bus.command(&Command::single(pan, 1e9).unwrap()).unwrap();
    assert_eq!(bus.goals_steps()[pan], hi, "1e9 must not become i32::MAX");
    bus.command(&Command::single(pan, -1e9).unwrap()).unwrap();
    assert_eq!(bus.goals_steps()[pan], lo);
    let before = *bus.goals_steps();
    match bus.command(&Command::named(&[("jaw_open", 0.3), ("eyes_pan", f64::NAN)]).unwrap()) {
        Err(TwinError::NotFinite {
            name: "eyes_pan", ..
        }) => {}
        other => panic!("NaN accepted by the serial bus: {other:?}"),
    }
    assert_eq!(
        *bus.goals_steps(),
        before,
        "a refused command changed goals"
    );
    bus.step(DT).unwrap();
    let (snap, _) = wait_device(&emu, Duration::from_secs(1), |s| {
        s.nodes[pan].goal_steps == lo
    });
    assert_eq!(snap.nodes[pan].goal_steps, lo);
}

#[test]
fn position_limits_are_written_from_the_calibration_and_verified() {
    let (mut bus, _emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let jaw = idx("jaw_open");
    let id = ACTUATORS[jaw].node_id();
    let read = |bus: &mut SerialBus<MemPort>| {
        let b = bus.read_field(id, ct::POSITION_LIMITS).unwrap();
        (ct::le_i32(&b, 4), ct::le_i32(&b, 0)) // (min at 52, max at 48)
    };
    assert_eq!(Some(read(&mut bus)), bus.calibration().range_steps(jaw));
    // A narrower calibration rewrites them.
    let mut cal = bus.calibration().clone();
    let c = &mut cal.actuators[jaw];
    c.max_steps = (c.min_steps + c.max_steps) / 2;
    c.max_si = f64::from(c.max_steps) * ACTUATORS[jaw].si_per_step();
    bus.set_calibration(cal.clone()).unwrap();
    assert_eq!(Some(read(&mut bus)), cal.range_steps(jaw));
    // The node itself refuses a goal beyond them (Data Limit Error), whatever the host sends.
    let beyond = cal.range_steps(jaw).unwrap().1 + 100;
    match bus.write_field(id, ct::GOAL_POSITION, &beyond.to_le_bytes()) {
        Err(TwinError::Status { fault, .. }) => {
            assert_eq!(
                fault,
                facetwin_twin::dxl::instructions::ResultFault::DataLimitError
            )
        }
        other => panic!("node accepted a goal beyond its limits: {other:?}"),
    }
}

/// The host stays silent (only the emulator's clock advances, which is not a host instruction):
/// every node stops within the bus watchdog time, reads -1, and refuses goals; the next cycle
/// reports it, typed, and `Safe` latches the emergency stop. A reconnect clears it.
#[test]
fn bus_watchdog_stops_the_motors_when_the_host_goes_silent() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(100));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    let pitch = idx("neck_pitch");
    safe.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    for _ in 0..10 {
        safe.step(DT).unwrap();
    }
    let t_last = safe.time_secs(); // lock-step: the device's clock too
    // Time passes on the device, the host says nothing.
    let mut adv = vec![];
    for _ in 0..60 {
        ins::write(
            &mut adv,
            BROADCAST_ID,
            ct::SIM_ADVANCE_US.addr,
            &5000u32.to_le_bytes(),
        )
        .unwrap();
    }
    safe.inner_mut()
        .port_mut()
        .write_all(&adv, Duration::from_millis(100))
        .unwrap();
    let (snap, _) = wait_device(&emu, Duration::from_secs(2), |s| {
        s.time_secs > t_last + 0.29 && s.at_rest()
    });
    assert_eq!(watchdog_trips(&snap), 32, "{:?}", snap.events);
    for e in &snap.events {
        let DeviceEvent::BusWatchdog {
            at_secs,
            silent_secs,
            ..
        } = e;
        assert!(
            (at_secs - t_last - 0.1).abs() < 1e-3,
            "fired at {at_secs} (last {t_last})"
        );
        assert!((silent_secs - 0.1).abs() < 1e-3);
    }
    assert!(snap.at_rest(), "motors still moving after the watchdog");
    let goal_pitch = safe.calibration().range_steps(pitch).unwrap().1;
    assert!(
        snap.nodes[pitch].position_steps < goal_pitch - 100,
        "it kept going"
    );
    assert!(
        snap.nodes
            .iter()
            .all(|n| n.bus_watchdog == ct::BUS_WATCHDOG_ERROR)
    );
    // The host comes back after a wall-clock gap longer than the watchdog: reported, latched.
    std::thread::sleep(Duration::from_millis(120));
    match safe.step(DT) {
        Err(TwinError::BusWatchdog {
            id: 1,
            timeout_ms: 100,
            ..
        }) => {}
        other => panic!("expected a bus watchdog error, got {other:?}"),
    }
    assert!(safe.emergency_stopped().is_some());
    // Goals are refused by the device until cleared: the neck does not move.
    let held = emu.snapshot().nodes[pitch].position_steps;
    safe.inner_mut().cycle(DT).ok();
    assert_eq!(emu.snapshot().nodes[pitch].position_steps, held);
    // Initialising again clears it, and after the reset the robot is driveable again.
    safe.inner_mut().reinit().unwrap();
    safe.reset_emergency_stop();
    safe.command(&Command::single(pitch, 0.2).unwrap()).unwrap();
    assert!(run_until_settled(&mut safe, DT, 3.0).unwrap());
    assert!((safe.state().actuators[pitch].normalised - 0.2).abs() < 2e-3);
    // Re-armed by the first cycle after it.
    let (snap, _) = wait_device(&emu, Duration::from_secs(1), |s| {
        s.nodes.iter().all(|n| n.bus_watchdog == 5)
    });
    assert!(
        snap.nodes.iter().all(|n| n.bus_watchdog == 5),
        "re-armed at 5 x 20 ms"
    );
}

/// `kill -9` in process: the host vanishes without `Drop` (its port stays open, nothing more is
/// sent). A real-time device stops every motor within the bus watchdog time.
#[test]
fn host_that_vanishes_mid_move_leaves_the_motors_stopped_within_the_watchdog_time() {
    let cfg = SerialBusConfig {
        clock: SerialClock::Device,
        status_timeout: Duration::from_millis(250),
        bus_watchdog: Some(Duration::from_millis(100)),
        ..SerialBusConfig::default()
    };
    let (mut bus, emu) = rig_with(common::actuators(), EmulatorClock::Wall, cfg);
    bus.command(&Command::named(&[("neck_pitch", 1.0), ("neck_yaw", 0.9)]).unwrap())
        .unwrap();
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(60) {
        bus.step(DT).unwrap();
    }
    assert!(bus.state().any_moving());
    let gone = Instant::now();
    std::mem::forget(bus); // no Drop: what kill -9 leaves behind
    let (snap, waited) = wait_device(&emu, Duration::from_secs(3), |s| {
        watchdog_trips(s) == 32 && s.at_rest()
    });
    eprintln!(
        "host gone: all 32 nodes stopped by their bus watchdog after {:.0} ms (watchdog 100 ms)",
        waited.as_secs_f64() * 1e3
    );
    assert_eq!(watchdog_trips(&snap), 32);
    assert!(snap.at_rest());
    // 100 ms watchdog + braking (< 0.1 s at these speeds) + the emulator's 10 ms serve period.
    assert!(waited < Duration::from_millis(100 + 100 + 60), "{waited:?}");
    let _ = gone;
}

#[test]
fn dropping_the_bus_brings_the_robot_to_a_hold() {
    let (mut bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let pitch = idx("neck_pitch");
    bus.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    for _ in 0..10 {
        bus.step(DT).unwrap();
    }
    let goal = bus.goals_steps()[pitch];
    drop(bus);
    let (snap, _) = wait_device(&emu, Duration::from_secs(1), |s| {
        s.nodes[pitch].goal_steps != goal
    });
    assert!(
        snap.nodes[pitch].goal_steps < goal,
        "still heading for the old goal"
    );
}

/// Line garbage instead of every reply: three failed cycles in a row latch the emergency stop;
/// the hold still goes out (the device hears us) and the robot comes to rest short of its goal.
#[test]
fn persistent_garbage_escalates_to_the_emergency_stop_and_a_hold() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    let pitch = idx("neck_pitch");
    safe.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    for _ in 0..10 {
        safe.step(DT).unwrap();
    }
    emu.faults().garbage_instead_of_replies = true;
    for k in 1..=3 {
        assert!(safe.step(DT).is_err());
        assert_eq!(
            safe.emergency_stopped().is_some(),
            k == 3,
            "after {k} failed cycles"
        );
    }
    let faults = safe
        .events()
        .iter()
        .filter(|e| matches!(e, SafetyEvent::BusFault { .. }))
        .count();
    assert_eq!(faults, 3);
    assert!(matches!(
        safe.events().last(),
        Some(SafetyEvent::EmergencyStop { .. })
    ));
    assert!(matches!(
        safe.command(&Command::single(pitch, 0.5).unwrap()),
        Err(TwinError::EmergencyStop { .. })
    ));
    emu.faults().garbage_instead_of_replies = false;
    assert!(run_until_settled(&mut safe, DT, 2.0).unwrap());
    let (snap, _) = wait_device(&emu, Duration::from_secs(1), |s| s.at_rest());
    let max = safe.calibration().range_steps(pitch).unwrap().1;
    assert!(
        snap.at_rest() && snap.nodes[pitch].position_steps < max - 100,
        "{:?}",
        snap.nodes[pitch]
    );
}

/// A node that stops answering mid-move: typed, then escalated; the robot holds.
#[test]
fn node_that_stops_answering_escalates() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    safe.command(&Command::named(&[("eyes_pan", 1.0)]).unwrap())
        .unwrap();
    safe.step(DT).unwrap();
    emu.faults().silent.push(20);
    for _ in 0..3 {
        match safe.step(DT) {
            Err(TwinError::NoReply { id: 20, .. }) => {}
            other => panic!("expected no reply from id 20, got {other:?}"),
        }
    }
    let reason = safe.emergency_stopped().expect("latched").to_owned();
    assert!(
        reason.contains("3 failed bus cycles") && reason.contains("id 20"),
        "{reason}"
    );
}

/// An error status with the alert bit mid-move latches at once and holds the face.
#[test]
fn alert_bit_latches_at_once_and_holds() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    let pitch = idx("neck_pitch");
    safe.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    for _ in 0..10 {
        safe.step(DT).unwrap();
    }
    emu.faults().hardware_error.push((5, 0x04));
    assert!(matches!(
        safe.step(DT),
        Err(TwinError::Hardware {
            id: 5,
            bits: 0x04,
            ..
        })
    ));
    assert!(safe.emergency_stopped().is_some());
    let max = safe.calibration().range_steps(pitch).unwrap().1;
    let (snap, _) = wait_device(&emu, Duration::from_secs(1), |s| {
        s.nodes[pitch].goal_steps < max
    });
    assert!(
        snap.nodes[pitch].goal_steps < max - 100,
        "no hold went out: {:?}",
        snap.nodes[pitch]
    );
}

/// A node whose actuator jams mid-move: the bus keeps answering, the actuator reports that it is
/// not moving; `Safe` reports a stall (not `ok`, not the watchdog).
#[test]
fn jammed_actuator_mid_move_is_a_stall() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    let pitch = idx("neck_pitch");
    safe.command(&Command::single(pitch, 1.0).unwrap()).unwrap();
    for _ in 0..10 {
        safe.step(DT).unwrap();
    }
    emu.faults().stalled.push(ACTUATORS[pitch].node_id());
    // The jammed node reports no motion: "not moving" alone would call this settled.
    assert!(run_until_settled(&mut safe, DT, 2.0).unwrap());
    // Waiting for arrival instead finds the stall.
    assert!(!safe.run_until_arrived(DT, 2.0).unwrap());
    match safe.events() {
        [SafetyEvent::Stall { index, .. }] => assert_eq!(*index, pitch),
        other => panic!("expected one stall, got {other:?}"),
    }
}

/// The arming of later faults: `after_replies` swaps the plan in mid-run.
#[test]
fn fault_plan_arms_after_a_number_of_replies() {
    let (mut bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    *emu.faults() = FaultPlan {
        after_replies: Some((
            64,
            Box::new(FaultPlan {
                silent: vec![3],
                ..FaultPlan::default()
            }),
        )),
        ..FaultPlan::default()
    };
    bus.step(DT).unwrap();
    bus.step(DT).unwrap();
    assert!(matches!(
        bus.step(DT),
        Err(TwinError::NoReply { id: 3, .. })
    ));
}

/// A bus that fails one step mid-sweep (the link drops for a cycle).
struct FlakyBus {
    inner: MockBus,
    fail_at_step: u64,
    steps: u64,
}

impl FaceBus for FlakyBus {
    fn describe(&self) -> facetwin_twin::BusDescription {
        self.inner.describe()
    }
    fn calibration(&self) -> &Calibration {
        self.inner.calibration()
    }
    fn set_calibration(&mut self, cal: Calibration) -> facetwin_twin::Result<()> {
        self.inner.set_calibration(cal)
    }
    fn profile_limits(&self) -> &[facetwin_twin::ProfileLimits] {
        self.inner.profile_limits()
    }
    fn set_profile_limits(
        &mut self,
        l: &[facetwin_twin::ProfileLimits],
    ) -> facetwin_twin::Result<()> {
        self.inner.set_profile_limits(l)
    }
    fn command(&mut self, cmd: &Command) -> facetwin_twin::Result<CommandReport> {
        self.inner.command(cmd)
    }
    fn state(&self) -> &BusState {
        self.inner.state()
    }
    fn step(&mut self, dt: f64) -> facetwin_twin::Result<()> {
        self.steps += 1;
        if self.steps == self.fail_at_step {
            return Err(TwinError::Timeout {
                port: "flaky".into(),
                id: 22,
                name: "jaw_open",
                expected: "cycle read".into(),
                waited_ms: 20,
                received: 0,
                skipped: 0,
            });
        }
        self.inner.step(dt)
    }
    fn stop(&mut self, mode: StopMode) -> facetwin_twin::Result<()> {
        self.inner.stop(mode)
    }
}

#[test]
fn failed_sweep_returns_the_actuator_to_its_last_good_position_first() {
    // No hard stops: the sweep toward the maximum heads 10 % beyond the rated range.
    let jaw = idx("jaw_open");
    let mut probe = FlakyBus {
        inner: MockBus::new(),
        fail_at_step: u64::MAX,
        steps: 0,
    };
    let cfg = CalibrationConfig {
        only: Some(vec![jaw]),
        ..CalibrationConfig::default()
    };
    calibrate(&mut probe, &cfg, "probe", "2026-12-12").unwrap();
    // Fail three quarters into the run: well into a sweep.
    let mut bus = FlakyBus {
        inner: MockBus::new(),
        fail_at_step: probe.steps * 3 / 5,
        steps: 0,
    };
    let neutral = bus.calibration().neutral_steps(jaw);
    let e = calibrate(&mut bus, &cfg, "r", "2026-12-12").unwrap_err();
    assert!(matches!(e, TwinError::Timeout { .. }), "{e:?}");
    let a = bus.state().actuators[jaw];
    assert_eq!(
        a.goal_steps, neutral,
        "a failed sweep left its goal active: {a:?}"
    );
    assert!(
        (a.position_steps - neutral).abs() <= 1 && !a.moving,
        "{a:?}"
    );
}

#[test]
fn safe_refuses_a_calibration_beyond_the_rated_range() {
    let mut safe = Safe::new(MockBus::new(), SafetyConfig::default()).unwrap();
    let mut cal = Calibration::nominal();
    let c = &mut cal.actuators[idx("jaw_open")];
    c.max_steps *= 2;
    c.max_si *= 2.0;
    let e = safe.set_calibration(cal).unwrap_err();
    assert!(e.to_string().contains("jaw_open"), "{e}");
    assert_eq!(safe.calibration(), &Calibration::nominal());
}

/// The port going away mid-move latches the emergency stop at once (no N-cycle grace).
#[test]
fn lost_port_latches_at_once() {
    let (bus, emu) = rig_with(common::actuators(), EmulatorClock::Lockstep, lockstep(500));
    let mut safe = Safe::new(bus, SafetyConfig::default()).unwrap();
    safe.command(&Command::named(&[("neck_pitch", 1.0)]).unwrap())
        .unwrap();
    safe.step(DT).unwrap();
    emu.faults().die_after_replies = Some(5);
    assert!(matches!(safe.step(DT), Err(TwinError::PortGone { .. })));
    let reason = safe
        .emergency_stopped()
        .expect("latched at the first lost-port error");
    assert!(reason.contains("is gone"), "{reason}");
    assert!(matches!(
        safe.events(),
        [
            SafetyEvent::BusFault { consecutive: 1, .. },
            SafetyEvent::EmergencyStop { .. }
        ]
    ));
}
