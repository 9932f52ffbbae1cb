//! The device side of the protocol: [`Emulator`] reads instruction packets from a [`Port`] and
//! answers as 32 Pengrui actuator nodes (ids 1..=32, one per actuator), each with its own control
//! table ([`crate::dxl::control_table`]). What the actuators do is behind [`VirtualActuators`]:
//! [`KinematicActuators`] is a plain kinematic stepper model (the trapezoidal profile of
//! [`crate::profile`], optional hard stops); a MuJoCo-backed implementation plugs in the same way.
//!
//! Clock: [`EmulatorClock::Lockstep`] advances only when the host writes the vendor register
//! `SIM_ADVANCE_US` (deterministic; what tests and the twin use), [`EmulatorClock::Wall`] follows
//! real time (a stand-in for a real robot).
//!
//! [`FaultPlan`] injects the faults a real bus has (corrupted CRC, silent nodes, garbage on the
//! line, hardware errors, a stalled actuator, the device dying or hanging mid-cycle) for tests of
//! the host side; [`FaultPlan::after_replies`] arms a plan mid-run (e.g. mid-move).
//!
//! Safety registers behave as the ROBOTIS e-Manual specifies for the X-series:
//! - Min/Max Position Limit (52/48, EEPROM; factory default here: the actuator's rated range): a
//!   goal outside them is refused (Data Limit Error on a unicast write; a sync write record is
//!   dropped) and the node keeps its previous goal.
//! - Bus Watchdog (98, RAM, unit 20 ms): while torque is on and the value is 1..=127, a node that
//!   receives no instruction packet for longer than the set time stops (brakes at its profile's
//!   deceleration and holds), the register reads -1 (0xFF), and goal writes are refused (Data
//!   Range Error) until the host writes 0. The emulator's clock-advance packet (`SIM_ADVANCE_US`)
//!   is the passing of time, not a host instruction: it does not feed the watchdog, so lock-step
//!   tests can let time pass with the host silent. Each trip is recorded ([`DeviceEvent`]).
//!
//! [`Emulator::snapshot`] (and [`EmulatorHandle::snapshot`] for one on a thread) shows what the
//! device is doing, for tests that check the robot reached its safe state.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};

use crate::bus::rated_limits;
use crate::calibration::Calibration;
use crate::dxl::control_table::{self as ct, Field};
use crate::dxl::framing::{BROADCAST_ID, Decoder, Packet};
use crate::dxl::instructions::{self as ins, ERROR_ALERT, Instruction, ResultFault};
use crate::error::{Result, TwinError};
use crate::port::Port;
use crate::profile::{ProfileLimits, StepperBank, StepperSample};
use crate::steps::{hold_goal_steps, steps_from_f64};

/// The actuators behind the emulated nodes. Index `i` is node id `i + 1`. Units: steps, seconds.
/// Not `Send` by requirement: the MuJoCo-backed [`crate::TwinActuators`] holds a render context and
/// runs its emulator on the thread that made it ([`Emulator::run_until`]); [`spawn_emulator`] needs `Send`.
pub trait VirtualActuators {
    /// Number of actuators (ids 1..=len).
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn set_goal(&mut self, index: usize, goal_steps: i32);
    fn set_limits(&mut self, index: usize, limits: ProfileLimits);
    fn set_torque(&mut self, index: usize, on: bool);
    /// Advances the actuators' time by `dt_secs`.
    fn advance(&mut self, dt_secs: f64);
    fn sample(&self, index: usize) -> StepperSample;
    /// Hardware error bits the actuator raises by itself (0 = none).
    fn hardware_error(&self, _index: usize) -> u8 {
        0
    }
    /// The node was rebooted.
    fn reboot(&mut self, _index: usize) {}
}

/// Kinematic stepper model: each actuator follows its trapezoidal profile exactly; optional hard
/// stops where it stalls.
#[derive(Clone, Debug)]
pub struct KinematicActuators {
    bank: StepperBank,
}

impl Default for KinematicActuators {
    fn default() -> Self {
        Self::new()
    }
}

impl KinematicActuators {
    /// At rest at the nominal neutral pose, rated limits, no hard stops.
    pub fn new() -> Self {
        let cal = Calibration::nominal();
        let start: Vec<i32> = (0..ACTUATOR_COUNT).map(|i| cal.neutral_steps(i)).collect();
        Self {
            bank: StepperBank::new(&start, &rated_limits()),
        }
    }

    /// Hard stops at every actuator's rated range, like the real face.
    pub fn with_rated_hard_stops(mut self) -> Self {
        for s in ACTUATORS.iter() {
            self.set_hard_stops_si(s.index, Some((s.min_si, s.max_si)));
        }
        self
    }

    /// Sets (or removes) the hard stops of one actuator, in SI.
    pub fn set_hard_stops_si(&mut self, index: usize, stops_si: Option<(f64, f64)>) {
        if let Some(spec) = ACTUATORS.get(index) {
            let s = spec.si_per_step();
            let st = |x: f64| steps_from_f64(x / s);
            let stops = stops_si.and_then(|(a, b)| Some((st(a)?, st(b)?)));
            self.bank.set_hard_stops(index, stops);
        }
    }

    pub fn bank(&self) -> &StepperBank {
        &self.bank
    }
    pub fn bank_mut(&mut self) -> &mut StepperBank {
        &mut self.bank
    }
}

impl VirtualActuators for KinematicActuators {
    fn len(&self) -> usize {
        self.bank.len()
    }
    fn set_goal(&mut self, index: usize, goal_steps: i32) {
        self.bank.set_goal(index, goal_steps);
    }
    fn set_limits(&mut self, index: usize, limits: ProfileLimits) {
        self.bank.set_limits(index, limits);
    }
    fn set_torque(&mut self, index: usize, on: bool) {
        self.bank.set_torque(index, on);
    }
    fn advance(&mut self, dt_secs: f64) {
        self.bank.advance(dt_secs);
    }
    fn sample(&self, index: usize) -> StepperSample {
        self.bank.sample(index)
    }
}

/// How the emulator's time passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EmulatorClock {
    /// Only when the host writes `SIM_ADVANCE_US` (deterministic).
    Lockstep,
    /// Real time (the one place in this crate that follows the wall clock, as a real device does).
    Wall,
}

/// Faults to inject (shared with the test through [`EmulatorHandle::faults`]).
#[derive(Clone, Debug, Default)]
pub struct FaultPlan {
    /// `(id, n)`: corrupt the CRC of the next `n` replies of node `id`.
    pub corrupt_crc: Vec<(u8, u32)>,
    /// Nodes that never answer.
    pub silent: Vec<u8>,
    /// Put line garbage (including a partial header) before every reply.
    pub garbage_before_replies: bool,
    /// `(id, bits)`: raise these hardware error bits on node `id` (cleared by a reboot).
    pub hardware_error: Vec<(u8, u8)>,
    /// Close the port (the device is gone) after this many more replies.
    pub die_after_replies: Option<u64>,
    /// Stop answering anything (port stays open) after this many more replies.
    pub hang_after_replies: Option<u64>,
    /// Nodes whose actuator is jammed: it stops where it is and no longer follows goals (the node
    /// still answers, reporting where it is).
    pub stalled: Vec<u8>,
    /// Replace every reply by line garbage (no valid frame).
    pub garbage_instead_of_replies: bool,
    /// `(n, plan)`: after `n` more replies, this plan replaces the current one.
    pub after_replies: Option<(u64, Box<FaultPlan>)>,
}

/// Something the emulated device did by itself.
#[derive(Clone, Debug, PartialEq)]
pub enum DeviceEvent {
    /// Node `id`'s Bus Watchdog fired at `at_secs` (emulated time): no instruction for
    /// `silent_secs`; it brakes to `hold_steps` and holds.
    BusWatchdog {
        id: u8,
        at_secs: f64,
        silent_secs: f64,
        hold_steps: i32,
    },
}

/// What one emulated node shows.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodeSnapshot {
    pub position_steps: i32,
    pub velocity_steps_per_s: f64,
    pub moving: bool,
    pub torque: bool,
    /// The Bus Watchdog register (0xFF after it fired).
    pub bus_watchdog: u8,
    pub goal_steps: i32,
}

/// What the emulated device shows: its clock, its nodes, what it did by itself.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeviceSnapshot {
    pub time_secs: f64,
    pub nodes: Vec<NodeSnapshot>,
    pub events: Vec<DeviceEvent>,
}

impl DeviceSnapshot {
    /// True when no node moves.
    pub fn at_rest(&self) -> bool {
        self.nodes.iter().all(|n| !n.moving)
    }
}

/// Counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    pub packets: u64,
    pub replies: u64,
    pub bad_frames: u64,
    pub advances: u64,
}

struct Node {
    table: Vec<u8>,
    hw_error: u8,
    stalled: bool,
}

fn put(table: &mut [u8], f: Field, bytes: &[u8]) {
    let a = usize::from(f.addr);
    if let Some(dst) = table.get_mut(a..a + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn get_u32(table: &[u8], f: Field) -> u32 {
    ct::le_i32(table, usize::from(f.addr)) as u32
}

fn overlaps(addr: u16, len: usize, f: Field) -> bool {
    usize::from(addr) < usize::from(f.end()) && usize::from(addr) + len > usize::from(f.addr)
}

/// Factory position limits of node `i`: the actuator's rated range in steps.
fn rated_range_steps(i: usize) -> (i32, i32) {
    ACTUATORS.get(i).map_or((i32::MIN, i32::MAX), |spec| {
        let s = spec.si_per_step();
        (
            steps_from_f64(spec.min_si / s).unwrap_or(i32::MIN),
            steps_from_f64(spec.max_si / s).unwrap_or(i32::MAX),
        )
    })
}

impl Node {
    fn new(id: u8, rated: ProfileLimits) -> Self {
        let (lo, hi) = rated_range_steps(usize::from(id).saturating_sub(1));
        let mut table = vec![0u8; ct::TABLE_LEN];
        let (v, a) = rated.to_wire();
        put(
            &mut table,
            ct::MODEL_NUMBER,
            &ct::PENGRUI_MODEL_NUMBER.to_le_bytes(),
        );
        put(&mut table, ct::FIRMWARE_VERSION, &[ct::PENGRUI_FIRMWARE]);
        put(&mut table, ct::ID, &[id]);
        put(&mut table, ct::BAUD_RATE, &[3]);
        put(&mut table, ct::OPERATING_MODE, &[4]);
        put(&mut table, ct::ACCELERATION_LIMIT, &a.to_le_bytes());
        put(&mut table, ct::VELOCITY_LIMIT, &v.to_le_bytes());
        put(&mut table, ct::MAX_POSITION_LIMIT, &hi.to_le_bytes());
        put(&mut table, ct::MIN_POSITION_LIMIT, &lo.to_le_bytes());
        put(&mut table, ct::STATUS_RETURN_LEVEL, &[2]);
        put(&mut table, ct::PRESENT_INPUT_VOLTAGE, &120u16.to_le_bytes());
        put(&mut table, ct::PRESENT_TEMPERATURE, &[30]);
        Self {
            table,
            hw_error: 0,
            stalled: false,
        }
    }

    fn torque(&self) -> bool {
        self.table[usize::from(ct::TORQUE_ENABLE.addr)] != 0
    }

    fn bus_watchdog(&self) -> u8 {
        self.table[usize::from(ct::BUS_WATCHDOG.addr)]
    }

    /// When the armed watchdog fires (emulated µs), given the last instruction's time.
    fn watchdog_deadline_us(&self, last_instruction_us: u64) -> Option<u64> {
        let v = self.bus_watchdog();
        (self.torque() && (1..=127).contains(&v))
            .then(|| last_instruction_us + u64::from(v) * ct::BUS_WATCHDOG_UNIT_MS * 1000)
    }

    fn limits(&self, fallback: ProfileLimits) -> ProfileLimits {
        let cap = ProfileLimits::from_wire(
            get_u32(&self.table, ct::VELOCITY_LIMIT),
            get_u32(&self.table, ct::ACCELERATION_LIMIT),
            fallback,
        );
        ProfileLimits::from_wire(
            get_u32(&self.table, ct::PROFILE_VELOCITY),
            get_u32(&self.table, ct::PROFILE_ACCELERATION),
            cap,
        )
        .min(cap)
    }
}

/// The emulated chain of 32 nodes on one port.
pub struct Emulator<P: Port, A: VirtualActuators> {
    port: Option<P>,
    act: A,
    nodes: Vec<Node>,
    rated: Vec<ProfileLimits>,
    decoder: Decoder,
    rx: Vec<u8>,
    tx: Vec<u8>,
    clock: EmulatorClock,
    time_us: u64,
    wall_last: Option<Instant>,
    faults: Arc<Mutex<FaultPlan>>,
    hung: bool,
    stats: EmulatorStats,
    last_instruction_us: u64,
    snapshot: Arc<Mutex<DeviceSnapshot>>,
}

fn lock<T>(f: &Mutex<T>) -> MutexGuard<'_, T> {
    f.lock().unwrap_or_else(|p| p.into_inner())
}

impl<P: Port, A: VirtualActuators> Emulator<P, A> {
    pub fn new(port: P, mut act: A, clock: EmulatorClock) -> Self {
        let rated = rated_limits();
        let n = act.len();
        let nodes = (0..n)
            .map(|i| Node::new((i + 1) as u8, rated.get(i).copied().unwrap_or(rated[0])))
            .collect();
        for i in 0..n {
            act.set_torque(i, false);
        }
        Self {
            port: Some(port),
            act,
            nodes,
            rated,
            decoder: Decoder::new(),
            rx: vec![0; 4096],
            tx: Vec::with_capacity(2048),
            clock,
            time_us: 0,
            wall_last: None,
            faults: Arc::new(Mutex::new(FaultPlan::default())),
            hung: false,
            stats: EmulatorStats::default(),
            last_instruction_us: 0,
            snapshot: Arc::new(Mutex::new(DeviceSnapshot::default())),
        }
    }

    /// What the device shows (updated as it serves), shared.
    pub fn snapshot(&self) -> Arc<Mutex<DeviceSnapshot>> {
        self.snapshot.clone()
    }

    fn publish(&mut self) {
        let nodes = (0..self.nodes.len())
            .map(|i| {
                let s = self.act.sample(i);
                let t = &self.nodes[i].table;
                NodeSnapshot {
                    position_steps: s.position_steps,
                    velocity_steps_per_s: s.velocity_steps_per_s,
                    moving: s.moving,
                    torque: self.nodes[i].torque(),
                    bus_watchdog: self.nodes[i].bus_watchdog(),
                    goal_steps: ct::le_i32(t, usize::from(ct::GOAL_POSITION.addr)),
                }
            })
            .collect();
        let mut snap = lock(&self.snapshot);
        snap.time_secs = self.time_us as f64 * 1e-6;
        snap.nodes = nodes;
    }

    /// The earliest time (µs) an armed bus watchdog fires.
    fn next_watchdog_us(&self) -> Option<u64> {
        self.nodes
            .iter()
            .filter_map(|n| n.watchdog_deadline_us(self.last_instruction_us))
            .min()
    }

    /// Fires every armed watchdog whose time has passed: the node brakes and holds, reads -1.
    fn fire_watchdogs(&mut self) {
        for i in 0..self.nodes.len() {
            let Some(deadline) = self.nodes[i].watchdog_deadline_us(self.last_instruction_us)
            else {
                continue;
            };
            if self.time_us < deadline {
                continue;
            }
            let s = self.act.sample(i);
            let l = self.nodes[i].limits(self.rated[i]);
            let hold = hold_goal_steps(f64::from(s.position_steps), s.velocity_steps_per_s, l)
                .unwrap_or(s.position_steps);
            self.act.set_goal(i, hold);
            put(
                &mut self.nodes[i].table,
                ct::GOAL_POSITION,
                &hold.to_le_bytes(),
            );
            put(
                &mut self.nodes[i].table,
                ct::BUS_WATCHDOG,
                &[ct::BUS_WATCHDOG_ERROR],
            );
            lock(&self.snapshot).events.push(DeviceEvent::BusWatchdog {
                id: (i + 1) as u8,
                at_secs: self.time_us as f64 * 1e-6,
                silent_secs: (self.time_us - self.last_instruction_us) as f64 * 1e-6,
                hold_steps: hold,
            });
        }
    }

    /// The fault plan, to change while running.
    pub fn faults(&self) -> Arc<Mutex<FaultPlan>> {
        self.faults.clone()
    }
    pub fn actuators(&self) -> &A {
        &self.act
    }
    pub fn actuators_mut(&mut self) -> &mut A {
        &mut self.act
    }
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }
    /// Emulated time (s).
    pub fn time_secs(&self) -> f64 {
        self.time_us as f64 * 1e-6
    }
    /// False once the emulated device died (fault plan) or its port went away.
    pub fn alive(&self) -> bool {
        self.port.is_some()
    }

    /// Advances the actuators by `dt_us`, stopping on the way at the moment a bus watchdog fires.
    fn advance(&mut self, dt_us: u64) {
        if dt_us == 0 {
            return;
        }
        let mut left = dt_us;
        while let Some(t) = self.next_watchdog_us()
            && t <= self.time_us + left
        {
            let step = t.saturating_sub(self.time_us);
            if step > 0 {
                self.act.advance(step as f64 * 1e-6);
            }
            self.time_us += step;
            left -= step;
            self.fire_watchdogs();
        }
        if left > 0 {
            self.act.advance(left as f64 * 1e-6);
            self.time_us += left;
        }
        self.stats.advances += 1;
    }

    /// Waits up to `timeout` for bytes, then handles every complete packet. Returns `Ok(false)`
    /// when the device is gone (port closed by the peer, or a `die` fault).
    pub fn serve(&mut self, timeout: Duration) -> Result<bool> {
        let Some(port) = self.port.as_mut() else {
            return Ok(false);
        };
        let n = match port.read(&mut self.rx, timeout) {
            Ok(n) => n,
            Err(TwinError::PortGone { .. }) => {
                self.port = None;
                return Ok(false);
            }
            Err(e) => return Err(e),
        };
        if self.clock == EmulatorClock::Wall {
            let now = Instant::now();
            let last = *self.wall_last.get_or_insert(now);
            self.wall_last = Some(now);
            self.advance((now - last).as_micros() as u64);
        }
        if n == 0 || self.hung {
            self.publish();
            return Ok(true);
        }
        self.decoder.push(&self.rx[..n]);
        while let Some(r) = self.decoder.next_packet() {
            match r {
                Ok(Packet::Instruction {
                    id,
                    instruction,
                    params,
                }) => {
                    self.stats.packets += 1;
                    self.tx.clear();
                    let stop = self.handle(id, instruction, &params);
                    if !self.tx.is_empty() {
                        let out = std::mem::take(&mut self.tx);
                        let res = match self.port.as_mut() {
                            Some(p) => p.write_all(&out, Duration::from_millis(200)),
                            None => Ok(()),
                        };
                        self.tx = out;
                        if let Err(TwinError::PortGone { .. }) = res {
                            self.port = None;
                            return Ok(false);
                        }
                        res?;
                    }
                    match stop {
                        Stop::No => {}
                        Stop::Die => {
                            self.port = None;
                            return Ok(false);
                        }
                        Stop::Hang => {
                            self.hung = true;
                            return Ok(true);
                        }
                    }
                }
                Ok(Packet::Status { .. }) => {} // another device's reply on a shared line
                Err(_) => self.stats.bad_frames += 1, // never act on a bad frame
            }
        }
        self.publish();
        Ok(true)
    }

    /// Serves until `stop` is set or the device is gone.
    pub fn run_until(&mut self, stop: &AtomicBool) -> Result<EmulatorStats> {
        while !stop.load(Ordering::Relaxed) {
            if !self.serve(Duration::from_millis(10))? {
                break;
            }
        }
        Ok(self.stats)
    }

    fn index_of(&self, id: u8) -> Option<usize> {
        let i = usize::from(id).checked_sub(1)?;
        (i < self.nodes.len()).then_some(i)
    }

    fn refresh(&mut self, i: usize) {
        let s = self.act.sample(i);
        let tick = ((self.time_us / 1000) % 32768) as u16;
        let hw = self.nodes[i].hw_error | self.act.hardware_error(i);
        let t = &mut self.nodes[i].table;
        put(t, ct::REALTIME_TICK, &tick.to_le_bytes());
        put(t, ct::MOVING, &[u8::from(s.moving)]);
        put(
            t,
            ct::MOVING_STATUS,
            &[u8::from(s.moving) << 1 | u8::from(!s.moving)],
        );
        let v = steps_from_f64(s.velocity_steps_per_s).unwrap_or(0);
        put(t, ct::PRESENT_VELOCITY, &v.to_le_bytes());
        put(t, ct::PRESENT_POSITION, &s.position_steps.to_le_bytes());
        put(t, ct::HARDWARE_ERROR_STATUS, &[hw]);
    }

    /// Appends a reply from node `id`, applying the fault plan. Returns what to do afterwards.
    fn reply(&mut self, id: u8, fault: Option<ResultFault>, data: &[u8]) -> Stop {
        let mut f = lock(&self.faults);
        if f.silent.contains(&id) {
            return Stop::No;
        }
        let hw = self
            .index_of(id)
            .map_or(0, |i| self.nodes[i].hw_error | self.act.hardware_error(i));
        let error = fault.map_or(0, ResultFault::code) | if hw != 0 { ERROR_ALERT } else { 0 };
        if f.garbage_before_replies || f.garbage_instead_of_replies {
            self.tx
                .extend_from_slice(&[0x00, 0x13, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF]);
        }
        if f.garbage_instead_of_replies {
            self.tx.extend_from_slice(&[0x5A; 11]);
            return Stop::No;
        }
        let start = self.tx.len();
        if ins::status(&mut self.tx, id, error, data).is_err() {
            self.tx.truncate(start);
            return Stop::No;
        }
        if let Some(entry) = f.corrupt_crc.iter_mut().find(|(i, n)| *i == id && *n > 0) {
            entry.1 -= 1;
            if let Some(last) = self.tx.last_mut() {
                *last ^= 0x5A;
            }
        }
        self.stats.replies += 1;
        if let Some((n, _)) = &mut f.after_replies {
            *n = n.saturating_sub(1);
            if *n == 0
                && let Some((_, next)) = f.after_replies.take()
            {
                *f = *next;
            }
        }
        let plan = &mut *f;
        for (counter, action) in [
            (&mut plan.die_after_replies, Stop::Die),
            (&mut plan.hang_after_replies, Stop::Hang),
        ] {
            if let Some(n) = counter {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    *counter = None;
                    return action;
                }
            }
        }
        Stop::No
    }

    fn targets(&self, id: u8) -> Vec<usize> {
        if id == BROADCAST_ID {
            (0..self.nodes.len()).collect()
        } else {
            self.index_of(id).into_iter().collect()
        }
    }

    fn handle(&mut self, id: u8, instruction: u8, params: &[u8]) -> Stop {
        {
            let mut f = lock(&self.faults);
            for (hid, bits) in std::mem::take(&mut f.hardware_error) {
                if let Some(i) = self.index_of(hid) {
                    self.nodes[i].hw_error |= bits;
                }
            }
            for sid in std::mem::take(&mut f.stalled) {
                if let Some(i) = self.index_of(sid) {
                    // Jammed: it stops dead where it is and follows no goal any more.
                    self.nodes[i].stalled = true;
                    let on = self.nodes[i].torque();
                    self.act.set_torque(i, false);
                    self.act.set_torque(i, on);
                }
            }
        }
        let unicast = id != BROADCAST_ID;
        let is_advance = matches!(
            Instruction::parse(instruction, params),
            Instruction::Write { addr, .. } if addr == ct::SIM_ADVANCE_US.addr
        );
        if !is_advance {
            self.last_instruction_us = self.time_us; // every host instruction feeds the watchdog
        }
        match Instruction::parse(instruction, params) {
            Instruction::Ping => {
                for i in self.targets(id) {
                    let t = &self.nodes[i].table;
                    let data = [t[0], t[1], t[usize::from(ct::FIRMWARE_VERSION.addr)]];
                    let s = self.reply((i + 1) as u8, None, &data);
                    if s != Stop::No {
                        return s;
                    }
                }
                Stop::No
            }
            Instruction::Read { addr, len } => match self.index_of(id) {
                Some(i) => self.read_reply(i, addr, len),
                None => Stop::No,
            },
            Instruction::Write { addr, data } => {
                if addr == ct::SIM_ADVANCE_US.addr && data.len() == 4 {
                    if self.clock == EmulatorClock::Lockstep {
                        self.advance(u64::from(u32::from_le_bytes([
                            data[0], data[1], data[2], data[3],
                        ])));
                    }
                    return if unicast && self.index_of(id).is_some() {
                        self.reply(id, None, &[])
                    } else {
                        Stop::No
                    };
                }
                let targets = self.targets(id);
                let mut fault = None;
                for &i in &targets {
                    fault = self.write(i, addr, data);
                }
                if unicast && !targets.is_empty() {
                    self.reply(id, fault, &[])
                } else {
                    Stop::No
                }
            }
            Instruction::Reboot => match self.index_of(id) {
                Some(i) => {
                    let rated = self.rated[i];
                    let stalled = self.nodes[i].stalled;
                    self.nodes[i] = Node::new(id, rated);
                    self.nodes[i].stalled = stalled; // a reboot does not free a jammed actuator
                    self.act.set_torque(i, false);
                    self.act.reboot(i);
                    self.reply(id, None, &[])
                }
                None => Stop::No,
            },
            Instruction::SyncRead { addr, len, ids } => {
                for &nid in ids {
                    if let Some(i) = self.index_of(nid) {
                        let s = self.read_reply(i, addr, len);
                        if s != Stop::No {
                            return s;
                        }
                    }
                }
                Stop::No
            }
            Instruction::SyncWrite { addr, len, data } => {
                // All or nothing: a record set that does not fit the table is ignored whole. A
                // record a node refuses (no status on a sync write) leaves that node unchanged.
                if !ct::writable(addr, len) {
                    return Stop::No;
                }
                for (nid, d) in ins::sync_write_records(data, len) {
                    if let Some(i) = self.index_of(nid) {
                        let _refused = self.write(i, addr, d);
                    }
                }
                Stop::No
            }
            Instruction::Unknown { .. } => {
                if unicast && self.index_of(id).is_some() {
                    self.reply(id, Some(ResultFault::InstructionError), &[])
                } else {
                    Stop::No
                }
            }
            Instruction::Malformed { .. } => {
                if unicast && self.index_of(id).is_some() {
                    self.reply(id, Some(ResultFault::DataLengthError), &[])
                } else {
                    Stop::No
                }
            }
        }
    }

    fn read_reply(&mut self, i: usize, addr: u16, len: u16) -> Stop {
        let id = (i + 1) as u8;
        if !ct::in_table(addr, len) {
            return self.reply(id, Some(ResultFault::AccessError), &[]);
        }
        self.refresh(i);
        let a = usize::from(addr);
        let data = self.nodes[i].table[a..a + usize::from(len)].to_vec();
        self.reply(id, None, &data)
    }

    /// Applies a write to node `i`; returns the fault to report, if any.
    fn write(&mut self, i: usize, addr: u16, data: &[u8]) -> Option<ResultFault> {
        let len = u16::try_from(data.len()).unwrap_or(u16::MAX);
        if !ct::writable(addr, len) {
            return Some(ResultFault::AccessError);
        }
        if addr < ct::RAM_START && self.nodes[i].torque() {
            return Some(ResultFault::AccessError); // EEPROM is locked while torque is on (X-series rule)
        }
        let a = usize::from(addr);
        // Check the new image before committing it.
        let mut next = self.nodes[i].table.clone();
        next[a..a + data.len()].copy_from_slice(data);
        let wd_error = self.nodes[i].bus_watchdog() == ct::BUS_WATCHDOG_ERROR;
        if overlaps(addr, data.len(), ct::BUS_WATCHDOG) {
            let v = next[usize::from(ct::BUS_WATCHDOG.addr)];
            // 0 clears; 1..=127 arms (not while in error); -1 is the device's to set.
            if v > 127 || (wd_error && v != 0) {
                return Some(ResultFault::DataRangeError);
            }
        }
        if overlaps(addr, data.len(), ct::GOAL_POSITION) {
            let wd_error_after = wd_error && next[usize::from(ct::BUS_WATCHDOG.addr)] != 0;
            if wd_error_after {
                return Some(ResultFault::DataRangeError); // goals are read-only after a watchdog trip
            }
            let lo = ct::le_i32(&next, usize::from(ct::MIN_POSITION_LIMIT.addr));
            let hi = ct::le_i32(&next, usize::from(ct::MAX_POSITION_LIMIT.addr));
            let goal = ct::le_i32(&next, usize::from(ct::GOAL_POSITION.addr));
            if goal < lo || goal > hi {
                return Some(ResultFault::DataLimitError);
            }
        }
        self.nodes[i].table = next;
        if overlaps(addr, data.len(), ct::TORQUE_ENABLE) {
            let on = self.nodes[i].torque();
            self.act.set_torque(i, on);
        }
        let limit_fields = [
            ct::PROFILE_ACCELERATION,
            ct::PROFILE_VELOCITY,
            ct::ACCELERATION_LIMIT,
            ct::VELOCITY_LIMIT,
        ];
        if limit_fields.iter().any(|f| overlaps(addr, data.len(), *f)) {
            let l = self.nodes[i].limits(self.rated[i]);
            self.act.set_limits(i, l);
        }
        if overlaps(addr, data.len(), ct::GOAL_POSITION) {
            let goal = ct::le_i32(&self.nodes[i].table, usize::from(ct::GOAL_POSITION.addr));
            if self.nodes[i].torque() && !self.nodes[i].stalled {
                self.act.set_goal(i, goal);
            }
        }
        None
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stop {
    No,
    Die,
    Hang,
}

/// An emulator running on its own thread.
pub struct EmulatorHandle {
    stop: Arc<AtomicBool>,
    faults: Arc<Mutex<FaultPlan>>,
    snapshot: Arc<Mutex<DeviceSnapshot>>,
    thread: Option<JoinHandle<Result<EmulatorStats>>>,
}

/// Starts `Emulator::new(port, actuators, clock)` on a thread.
pub fn spawn_emulator<P, A>(port: P, actuators: A, clock: EmulatorClock) -> EmulatorHandle
where
    P: Port + 'static,
    A: VirtualActuators + Send + 'static,
{
    let mut emu = Emulator::new(port, actuators, clock);
    let stop = Arc::new(AtomicBool::new(false));
    let faults = emu.faults();
    let snapshot = emu.snapshot();
    let s = stop.clone();
    let thread = std::thread::Builder::new()
        .name("facetwin-emulator".into())
        .spawn(move || emu.run_until(&s))
        .ok();
    EmulatorHandle {
        stop,
        faults,
        snapshot,
        thread,
    }
}

impl EmulatorHandle {
    /// The fault plan of the running emulator.
    pub fn faults(&self) -> MutexGuard<'_, FaultPlan> {
        lock(&self.faults)
    }
    /// What the device shows now.
    pub fn snapshot(&self) -> DeviceSnapshot {
        lock(&self.snapshot).clone()
    }
    /// True while the thread runs.
    pub fn running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
    /// Stops the thread (closing its port) and returns its counters.
    pub fn stop(mut self) -> Result<EmulatorStats> {
        self.join()
    }
    fn join(&mut self) -> Result<EmulatorStats> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(TwinError::Unsupported {
                what: "a panicking emulator thread",
                by: "emulator".into(),
            }),
            None => Ok(EmulatorStats::default()),
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        let _ = self.join();
    }
}
