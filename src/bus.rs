//! `--bus` specifications, and the `emulate` and `calibrate` commands.
//!
//! A bus spec is `twin` (the MuJoCo twin, default), `mock` (ideal steppers, no physics) or
//! `serial:PATH` (a DYNAMIXEL 2.0 bus: the real face, or `facetwin emulate`'s pseudo-terminal).
//! Everything above this module sees only `FaceBus`, through the safety layer.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_sim::FaceSim;
use facetwin_twin::emulator::{
    DeviceEvent, DeviceSnapshot, Emulator, EmulatorStats, FaultPlan, VirtualActuators,
};
use facetwin_twin::port::FdPort;
use facetwin_twin::{
    CalibrationConfig, EmulatorClock, FaceBus, KinematicActuators, MockBus, Safe, SafetyConfig,
    SerialBus, SerialBusConfig, TwinActuators, TwinBus, calibrate,
};

/// Which backend a command talks to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSpec {
    Twin,
    Mock,
    Serial(String),
}

impl BusSpec {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "twin" => Ok(BusSpec::Twin),
            "mock" => Ok(BusSpec::Mock),
            _ => match s.strip_prefix("serial:") {
                Some(p) if !p.is_empty() => Ok(BusSpec::Serial(p.to_string())),
                _ => bail!(
                    "`--bus {s}`: expected `twin`, `mock` or `serial:PATH` (e.g. serial:/dev/ttyUSB0, or the path `facetwin emulate` prints)"
                ),
            },
        }
    }
}

/// Clock of a serial bus: the device's own (a real robot, `emulate --clock wall`), or lock-step
/// with an emulator (`emulate --clock lockstep`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BusClock {
    Device,
    Lockstep,
}

/// Opens a bus. `load_sim` is called only for the twin.
/// `status_timeout_ms`: the longest wait for one status packet on a serial bus.
pub fn open_bus(
    spec: &BusSpec,
    clock: BusClock,
    baud: u32,
    status_timeout_ms: u64,
    load_sim: impl FnOnce() -> Result<FaceSim>,
) -> Result<Box<dyn FaceBus>> {
    Ok(match spec {
        BusSpec::Twin => Box::new(TwinBus::new(load_sim()?)?),
        BusSpec::Mock => Box::new(MockBus::new().with_rated_hard_stops()),
        BusSpec::Serial(path) => {
            let port = FdPort::open_serial(path, baud)
                .with_context(|| format!("cannot open serial port {path}"))?;
            let cfg = match clock {
                BusClock::Device => SerialBusConfig::default(),
                BusClock::Lockstep => SerialBusConfig::lockstep(),
            };
            let cfg = SerialBusConfig {
                status_timeout: std::time::Duration::from_millis(status_timeout_ms.max(1)),
                ..cfg
            };
            Box::new(SerialBus::open(port, cfg).with_context(|| format!("no Pengrui face answers on {path} (is `facetwin emulate` running, with the same --clock?)"))?)
        }
    })
}

/// Today's UTC date as YYYY-MM-DD (for the calibration file's date only).
pub fn today_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let days = (secs / 86_400) as i64;
    // Howard Hinnant's civil-from-days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// `facetwin calibrate`: sweep, write the file, print the table.
pub fn run_calibrate(
    bus: Box<dyn FaceBus>,
    only: &[String],
    robot_id: &str,
    date: &str,
    out: &Path,
) -> Result<()> {
    let mut cfg = CalibrationConfig::default();
    if !only.is_empty() {
        let mut idx = Vec::new();
        for name in only {
            let spec = actuator_by_name(name).with_context(|| {
                format!("unknown actuator `{name}` (run `facetwin model check` for the list)")
            })?;
            idx.push(spec.index);
        }
        cfg.only = Some(idx);
    }
    let backend = bus.describe().backend;
    let mut safe = Safe::new(bus, SafetyConfig::default())?;
    eprintln!(
        "calibrating {} actuator(s) on {backend} ...",
        cfg.only.as_ref().map_or(ACTUATORS.len(), Vec::len)
    );
    let cal = calibrate(&mut safe, &cfg, robot_id, date)
        .with_context(|| format!("calibration on {backend} failed"))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    cal.save(out)?;
    println!(
        "{:<22} {:>10} {:>10} {:>10}  {:<16} {:<16}",
        "actuator", "min", "neutral", "max", "min from", "max from"
    );
    for (i, a) in cal.actuators.iter().enumerate() {
        if cfg.only.as_ref().is_some_and(|o| !o.contains(&i)) {
            continue;
        }
        println!(
            "{:<22} {:>10.5} {:>10.5} {:>10.5}  {:<16} {:<16}",
            a.name,
            a.min_si,
            a.neutral_si,
            a.max_si,
            format!("{:?}", a.min_source),
            format!("{:?}", a.max_source)
        );
    }
    println!(
        "wrote {} (robot {robot_id}, {date}, backend {backend}; SI units: m or rad)",
        out.display()
    );
    Ok(())
}

/// Faults `facetwin emulate` injects, for tests of the host's safety chain. They start after
/// `--fault-after-replies` replies (0: from the start), e.g. mid-move.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct EmulatorFaults {
    /// Arm the faults below after this many replies.
    #[arg(long, default_value_t = 0)]
    pub fault_after_replies: u64,
    /// The link drops: the device closes its end of the line.
    #[arg(long)]
    pub fault_drop_link: bool,
    /// Line garbage instead of every reply.
    #[arg(long)]
    pub fault_garbage: bool,
    /// This node raises a hardware error (overheating): its status packets carry the alert bit.
    #[arg(long, value_name = "ID")]
    pub fault_alert: Option<u8>,
    /// This node's actuator jams where it is (the node still answers).
    #[arg(long, value_name = "ID")]
    pub fault_stall: Option<u8>,
    /// This node stops answering.
    #[arg(long, value_name = "ID")]
    pub fault_silent: Option<u8>,
}

impl EmulatorFaults {
    /// The fault plan these options describe (empty if none).
    pub fn plan(&self) -> FaultPlan {
        let faults = FaultPlan {
            die_after_replies: self.fault_drop_link.then_some(1),
            garbage_instead_of_replies: self.fault_garbage,
            hardware_error: self.fault_alert.map(|id| (id, 0x04)).into_iter().collect(),
            stalled: self.fault_stall.into_iter().collect(),
            silent: self.fault_silent.into_iter().collect(),
            ..FaultPlan::default()
        };
        if self.fault_after_replies == 0 {
            faults
        } else {
            FaultPlan {
                after_replies: Some((self.fault_after_replies, Box::new(faults))),
                ..FaultPlan::default()
            }
        }
    }
}

/// Prints what the device does by itself (bus watchdog trips, then when every node is at rest
/// again) as it happens, until `stop`.
fn print_device_events(snapshot: Arc<std::sync::Mutex<DeviceSnapshot>>, stop: Arc<AtomicBool>) {
    use std::io::Write;
    let mut printed = 0;
    let mut waiting_for_rest = false;
    while !stop.load(Ordering::SeqCst) {
        let (events, time_secs, at_rest) = {
            let s = snapshot.lock().unwrap_or_else(|p| p.into_inner());
            (s.events.clone(), s.time_secs, s.at_rest())
        };
        let mut out = std::io::stdout();
        for e in events.iter().skip(printed) {
            let DeviceEvent::BusWatchdog {
                id,
                at_secs,
                silent_secs,
                hold_steps,
            } = e;
            let _ = writeln!(
                out,
                "bus watchdog: id {id} stopped at {at_secs:.3} s (no instruction for {silent_secs:.3} s), holding at {hold_steps} steps"
            );
            waiting_for_rest = true;
        }
        printed = events.len();
        if waiting_for_rest && at_rest {
            let _ = writeln!(out, "bus watchdog: all nodes at rest at {time_secs:.3} s");
            waiting_for_rest = false;
        }
        let _ = out.flush();
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// Serves `emu` with `plan` until `stop` (or the device is gone), printing its device events.
fn serve_emulator<A: VirtualActuators>(
    mut emu: Emulator<FdPort, A>,
    plan: FaultPlan,
    stop: &AtomicBool,
) -> Result<EmulatorStats> {
    *emu.faults().lock().unwrap_or_else(|p| p.into_inner()) = plan;
    let done = Arc::new(AtomicBool::new(false));
    let (snap, d) = (emu.snapshot(), done.clone());
    let printer = std::thread::spawn(move || print_device_events(snap, d));
    let stats = emu.run_until(stop);
    // Let the printer show what happened last (a trip right before the end), then stop it.
    std::thread::sleep(std::time::Duration::from_millis(20));
    done.store(true, Ordering::SeqCst);
    let _ = printer.join();
    Ok(stats?)
}

/// `facetwin emulate`: the device side of the bus on a pseudo-terminal until Ctrl-C (or `for_secs`).
pub fn run_emulate(
    sim: Option<FaceSim>,
    clock: EmulatorClock,
    for_secs: Option<f64>,
    faults: &EmulatorFaults,
) -> Result<()> {
    let (master, path) = FdPort::open_pty().context("cannot open a pseudo-terminal")?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("cannot install the Ctrl-C handler")?;
    if let Some(secs) = for_secs {
        let s = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(secs.max(0.0)));
            s.store(true, Ordering::SeqCst);
        });
    }
    let kind = if sim.is_some() {
        "MuJoCo twin"
    } else {
        "kinematic steppers"
    };
    let clock_flag = match clock {
        EmulatorClock::Wall => "",
        EmulatorClock::Lockstep => " --bus-clock lockstep",
    };
    // The first line (path last) is what scripts and tests wait for. Nothing here may fail when
    // whoever started us stopped reading stdout.
    use std::io::Write;
    let mut out = std::io::stdout();
    let _ = writeln!(
        out,
        "emulating 32 Pengrui actuator nodes (ids 1-32, {kind}) on {}",
        path.display()
    );
    let _ = writeln!(
        out,
        "try: facetwin calibrate --bus serial:{}{clock_flag}",
        path.display()
    );
    let _ = out.flush();
    let plan = faults.plan();
    let stats = match sim {
        Some(sim) => serve_emulator(
            Emulator::new(master, TwinActuators::new(sim)?, clock),
            plan,
            &stop,
        )?,
        None => serve_emulator(
            Emulator::new(
                master,
                KinematicActuators::new().with_rated_hard_stops(),
                clock,
            ),
            plan,
            &stop,
        )?,
    };
    let _ = writeln!(
        out,
        "emulator stopped: {} packets, {} replies, {} bad frames",
        stats.packets, stats.replies, stats.bad_frames
    );
    Ok(())
}
