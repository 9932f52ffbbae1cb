//! Backends for the contract suite, all with the same hard stops.
#![allow(dead_code)]

use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_twin::emulator::{EmulatorClock, EmulatorHandle, KinematicActuators, spawn_emulator};
use facetwin_twin::port::{FdPort, MemPort, mem_pipe};
use facetwin_twin::{FaceBus, MockBus, SerialBus, SerialBusConfig};

/// The actuator whose mechanical stops lie inside its rated range, so calibration must find them by feedback.
pub const NARROW: &str = "neck_yaw";
/// Its stops (rad); neutral (0 rad) is inside.
pub const NARROW_STOPS_RAD: (f64, f64) = (-0.45, 0.4);

pub fn hard_stops() -> Vec<(usize, (f64, f64))> {
    let n = actuator_by_name(NARROW).unwrap().index;
    ACTUATORS
        .iter()
        .map(|s| {
            (
                s.index,
                if s.index == n {
                    NARROW_STOPS_RAD
                } else {
                    (s.min_si, s.max_si)
                },
            )
        })
        .collect()
}

pub fn mock() -> MockBus {
    let mut m = MockBus::new();
    for (i, st) in hard_stops() {
        m.set_hard_stops_si(i, Some(st));
    }
    m
}

pub fn actuators() -> KinematicActuators {
    let mut a = KinematicActuators::new();
    for (i, st) in hard_stops() {
        a.set_hard_stops_si(i, Some(st));
    }
    a
}

/// A bus with the emulator that serves it (dropped together).
pub struct Rig<B: FaceBus> {
    pub bus: B,
    pub emu: Option<EmulatorHandle>,
}

/// Lock-step, with a status timeout long enough for a loaded 2-core machine: the contract suite
/// runs its emulator threads beside every other test (the 20 ms default timed out once there).
/// Timeout behaviour itself is tested in `serial_faults.rs` with the default ([`serial_pty`]).
pub fn contract_config() -> SerialBusConfig {
    SerialBusConfig {
        status_timeout: std::time::Duration::from_millis(250),
        ..SerialBusConfig::lockstep()
    }
}

pub fn serial_mem() -> Rig<SerialBus<MemPort>> {
    serial_mem_with(SerialBusConfig::lockstep())
}

pub fn serial_mem_with(cfg: SerialBusConfig) -> Rig<SerialBus<MemPort>> {
    let (host, dev) = mem_pipe();
    let emu = spawn_emulator(dev, actuators(), EmulatorClock::Lockstep);
    let bus = SerialBus::open(host, cfg).expect("open serial bus over mem pipe");
    Rig {
        bus,
        emu: Some(emu),
    }
}

pub fn serial_pty() -> Rig<SerialBus<FdPort>> {
    serial_pty_with(SerialBusConfig::lockstep())
}

pub fn serial_pty_with(cfg: SerialBusConfig) -> Rig<SerialBus<FdPort>> {
    let (master, path) = FdPort::open_pty().expect("openpty");
    let emu = spawn_emulator(master, actuators(), EmulatorClock::Lockstep);
    let port = FdPort::open_serial(&path, 1_000_000).expect("open pty slave");
    let bus = SerialBus::open(port, cfg).expect("open serial bus over pty");
    Rig {
        bus,
        emu: Some(emu),
    }
}

pub fn temp_path(tag: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("facetwin-twin-{}-{tag}.json", std::process::id()))
}

/// The MuJoCo twin, with the same hard stops as the other backends.
#[cfg(feature = "sim")]
pub fn twin() -> facetwin_twin::TwinBus {
    let xml = manifest_dir().join("../mjcf/generated/pengrui.xml");
    let sim = facetwin_sim::FaceSim::load(&xml).expect("load the generated face model");
    let mut bus = facetwin_twin::TwinBus::new(sim).expect("twin bus");
    for (i, st) in hard_stops() {
        bus.set_hard_stops_si(i, Some(st));
    }
    bus
}

/// This package's folder, read when the test runs: `cargo test` sets `CARGO_MANIFEST_DIR` for the
/// test process. The compile-time `env!` value would name whichever checkout last built the
/// test binary when several checkouts share one target dir (cargo then reuses the binary).
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(
        || std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")),
        std::path::PathBuf::from,
    )
}
