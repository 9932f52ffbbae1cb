//! [`SerialBus`]: the [`FaceBus`] backend for the real robot, over DYNAMIXEL Protocol 2.0 on any
//! [`Port`] (serial device, pseudo-terminal to the emulator, in-memory pipe).
//!
//! One control cycle ([`FaceBus::step`]) is exactly: one sync write of all 32 goal positions, one
//! sync read of the 16-byte block `realtime tick .. present position` of all 32 nodes (plus, in
//! [`SerialClock::Lockstep`], one broadcast write that advances an emulated device's clock by `dt`).
//! The three packets go out in one port write.
//!
//! Faults are typed ([`TwinError`]) with the node id and what was expected: CRC errors, timeouts,
//! short frames, garbage, wrong replies, node status errors, hardware errors, the port going away.
//! Retries only where repeating is harmless: reads, pings, and writes of absolute values (goal
//! positions, limits); never the clock advance. After [`TwinError::PortGone`],
//! [`SerialBus::reconnect`] (or [`SerialBus::reconnect_with`]) brings the bus back without
//! restarting the program.
//!
//! Defence in depth at the wire, below the safety layer:
//! - every goal written is clamped to the calibrated step range here, whatever it came from: a
//!   command, a hold computed from received position and velocity, the present positions taken as
//!   goals at connect. A NaN command is refused.
//! - the devices' Min/Max Position Limit registers (52/48) are written from the calibration at
//!   connect and whenever the calibration changes, and verified by reading them back; the nodes
//!   themselves then refuse goals outside the calibrated range. (They are EEPROM registers, writable
//!   only with torque off: changing the calibration turns torque off for the two writes.)
//! - the nodes' Bus Watchdog (98, unit 20 ms) is armed ([`SerialBusConfig::bus_watchdog`]) with
//!   the first control cycle: a host that dies or hangs stops the motors after that time. (Between
//!   connect and the first cycle the goals are the present positions, so nothing moves; arming
//!   late lets a program load its models after opening the bus.) After a silence longer than it, the next
//!   cycle reads the register back and reports [`TwinError::BusWatchdog`] if a node stopped;
//!   [`SerialBus::reconnect`] clears it.
//! - dropping the bus brings the robot to the safe state (hold) before the port closes.

use std::time::{Duration, Instant};

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};

use crate::bus::{
    ActuatorFault, ActuatorState, BusDescription, BusState, Command, CommandReport, FaceBus,
    StopMode, check_dt, check_limits, rated_limits,
};
use crate::calibration::Calibration;
use crate::dxl::control_table::{self as ct, Field};
use crate::dxl::framing::{BROADCAST_ID, Decoder, Packet};
use crate::dxl::instructions::{self as ins, ERROR_ALERT, PingStatus, ResultFault};
use crate::error::{Result, TwinError, name_of_id};
use crate::port::Port;
use crate::profile::ProfileLimits;
use crate::steps::hold_goal_steps;

/// Where the bus's time comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SerialClock {
    /// The nodes' Realtime Tick (ms, unwrapped): a real robot; `step`'s `dt` only paces nothing.
    Device,
    /// Each step advances an emulated device by `dt` (vendor register `SIM_ADVANCE_US`) and the
    /// bus's time by the same amount: deterministic runs against the emulator.
    Lockstep,
}

/// Settings of a [`SerialBus`].
#[derive(Clone, Debug, PartialEq)]
pub struct SerialBusConfig {
    pub clock: SerialClock,
    /// Longest wait for one status packet.
    pub status_timeout: Duration,
    /// Longest wait to get one write out.
    pub write_timeout: Duration,
    /// Extra attempts for a read (or an idempotent write) that failed with a line error.
    pub retries: u32,
    /// Model number every node must report (`None`: accept any).
    pub expected_model: Option<u16>,
    /// After a line error, input is drained until quiet this long, before a retry.
    pub drain_quiet: Duration,
    /// The nodes' Bus Watchdog: they stop when no instruction arrives for this long (rounded up
    /// to 20 ms, at most 2.54 s); `None` leaves it off.
    pub bus_watchdog: Option<Duration>,
}

impl Default for SerialBusConfig {
    fn default() -> Self {
        Self {
            clock: SerialClock::Device,
            status_timeout: Duration::from_millis(20),
            write_timeout: Duration::from_millis(100),
            retries: 2,
            expected_model: Some(ct::PENGRUI_MODEL_NUMBER),
            drain_quiet: Duration::from_millis(2),
            bus_watchdog: Some(Duration::from_millis(500)),
        }
    }
}

impl SerialBusConfig {
    /// The Bus Watchdog register value for [`Self::bus_watchdog`] (0 = off, 1..=127 × 20 ms).
    pub fn bus_watchdog_register(&self) -> u8 {
        self.bus_watchdog.map_or(0, |d| {
            let units = d.as_millis().div_ceil(u128::from(ct::BUS_WATCHDOG_UNIT_MS));
            units.clamp(1, 127) as u8
        })
    }

    /// Lock-step with an emulator.
    pub fn lockstep() -> Self {
        Self {
            clock: SerialClock::Lockstep,
            ..Self::default()
        }
    }
}

/// Counters of a [`SerialBus`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SerialStats {
    pub cycles: u64,
    pub retries: u64,
    pub line_errors: u64,
    pub bytes_out: u64,
    pub bytes_in: u64,
}

/// The serial-bus backend.
pub struct SerialBus<P: Port> {
    port: P,
    cfg: SerialBusConfig,
    decoder: Decoder,
    rx: Vec<u8>,
    tx: Vec<u8>,
    scratch: Vec<u8>,
    ids: [u8; ACTUATOR_COUNT],
    calibration: Calibration,
    limits: Vec<ProfileLimits>,
    goals: [i32; ACTUATOR_COUNT],
    block: Vec<[u8; ct::CYCLE_READ_LEN as usize]>,
    hw_bits: [u8; ACTUATOR_COUNT],
    state: BusState,
    connected: bool,
    lockstep_us: u64,
    tick_ms: u64,
    last_tick: Option<u16>,
    last_send: Option<Instant>,
    watchdog_armed: bool,
    stats: SerialStats,
}

fn retryable(e: &TwinError) -> bool {
    matches!(
        e,
        TwinError::Frame { .. }
            | TwinError::Timeout { .. }
            | TwinError::ShortFrame { .. }
            | TwinError::UnexpectedReply { .. }
            | TwinError::NoReply { .. }
            | TwinError::Status {
                fault: ResultFault::CrcError,
                ..
            }
    )
}

impl<P: Port> SerialBus<P> {
    /// Opens the bus on `port`: pings all 32 nodes, writes the rated profile limits, enables torque,
    /// reads the present positions and takes them as goals (no jump on connect).
    pub fn open(port: P, cfg: SerialBusConfig) -> Result<Self> {
        let mut ids = [0u8; ACTUATOR_COUNT];
        for (slot, spec) in ids.iter_mut().zip(ACTUATORS.iter()) {
            *slot = spec.node_id();
        }
        let calibration = Calibration::nominal();
        let mut bus = Self {
            port,
            cfg,
            decoder: Decoder::new(),
            rx: vec![0; 4096],
            tx: Vec::with_capacity(1024),
            scratch: Vec::with_capacity(512),
            ids,
            calibration,
            limits: rated_limits(),
            goals: [0; ACTUATOR_COUNT],
            block: vec![[0; ct::CYCLE_READ_LEN as usize]; ACTUATOR_COUNT],
            hw_bits: [0; ACTUATOR_COUNT],
            state: BusState {
                time_secs: 0.0,
                actuators: vec![],
            },
            connected: true,
            lockstep_us: 0,
            tick_ms: 0,
            last_tick: None,
            last_send: None,
            watchdog_armed: false,
            stats: SerialStats::default(),
        };
        bus.init()?;
        Ok(bus)
    }

    fn init(&mut self) -> Result<()> {
        self.connected = true;
        self.decoder.clear();
        self.port.clear_input()?;
        for k in 0..ACTUATOR_COUNT {
            let id = self.ids[k];
            let p = self.ping(id)?;
            if let Some(m) = self.cfg.expected_model
                && p.model_number != m
            {
                return Err(TwinError::WrongModel {
                    id,
                    name: name_of_id(id),
                    expected: m,
                    got: p.model_number,
                });
            }
        }
        // Where the actuators are now: the goals at connect (no jump), clamped to the calibration.
        self.read_block_with_retries(false)?;
        for k in 0..ACTUATOR_COUNT {
            let present = CycleRecord::parse(&self.block[k]).position_steps;
            self.set_goal(k, present);
        }
        // Torque off (EEPROM writes need it) and a tripped bus watchdog cleared, then the limits.
        self.sync_write_u8(ct::TORQUE_ENABLE, 0)?;
        self.sync_write_u8(ct::BUS_WATCHDOG, 0)?;
        self.write_position_limits()?;
        let limits = self.limits.clone();
        self.write_limits(&limits)?;
        self.sync_write_u8(ct::TORQUE_ENABLE, 1)?;
        self.send_goals_now()?;
        self.watchdog_armed = false; // armed by the first cycle
        self.read_block_with_retries(false)?;
        self.last_tick = None;
        self.update_state();
        self.check_hardware()
    }

    /// Sets goal `k`, clamped to the calibrated step range: the one place goals are assigned.
    fn set_goal(&mut self, k: usize, steps: i32) {
        if let Some(g) = self.goals.get_mut(k) {
            *g = self.calibration.clamp_steps(k, steps);
        }
    }

    /// Writes the Min/Max Position Limit registers of every node from the calibration (torque must
    /// be off) and reads them back.
    fn write_position_limits(&mut self) -> Result<()> {
        let records: Vec<[u8; 8]> = (0..ACTUATOR_COUNT)
            .map(|k| {
                let (lo, hi) = self.calibration.range_steps(k).unwrap_or((0, 0));
                let mut r = [0u8; 8];
                r[..4].copy_from_slice(&hi.to_le_bytes()); // max at 48
                r[4..].copy_from_slice(&lo.to_le_bytes()); // min at 52
                r
            })
            .collect();
        self.tx.clear();
        let ids = self.ids;
        self.encode_sync_write(
            ct::POSITION_LIMITS.addr,
            ct::POSITION_LIMITS.size,
            ids.iter().zip(&records).map(|(&id, r)| (id, &r[..])),
            "position limits",
        )?;
        self.send()?;
        for k in 0..ACTUATOR_COUNT {
            self.verify_position_limits(k)?;
        }
        Ok(())
    }

    /// Reads node `k`'s position limits back and compares them with the calibration.
    fn verify_position_limits(&mut self, k: usize) -> Result<()> {
        let id = self.ids[k];
        let (lo, hi) = self.calibration.range_steps(k).unwrap_or((0, 0));
        let got = self.read_field(id, ct::POSITION_LIMITS)?;
        let (got_max, got_min) = (ct::le_i32(&got, 0), ct::le_i32(&got, 4));
        if (got_min, got_max) != (lo, hi) {
            return Err(TwinError::PositionLimits {
                id,
                name: name_of_id(id),
                expected_min: lo,
                expected_max: hi,
                got_min,
                got_max,
            });
        }
        Ok(())
    }

    /// After a silence longer than the bus watchdog allows, reads every node's Bus Watchdog back:
    /// a node that stopped is reported (its goals would be refused).
    fn check_bus_watchdog(&mut self) -> Result<()> {
        let Some(limit) = self.cfg.bus_watchdog else {
            return Ok(());
        };
        if !self.watchdog_armed {
            self.sync_write_u8(ct::BUS_WATCHDOG, self.cfg.bus_watchdog_register())?;
            self.watchdog_armed = true;
            return Ok(());
        }
        let timeout_ms = u64::from(self.cfg.bus_watchdog_register()) * ct::BUS_WATCHDOG_UNIT_MS;
        let silent = self
            .last_send
            .is_some_and(|t| t.elapsed() + Duration::from_millis(5) >= limit);
        if !silent {
            return Ok(());
        }
        for k in 0..ACTUATOR_COUNT {
            let id = self.ids[k];
            let v = self.read_field(id, ct::BUS_WATCHDOG)?;
            if v.first().copied() == Some(ct::BUS_WATCHDOG_ERROR) {
                return Err(TwinError::BusWatchdog {
                    id,
                    name: name_of_id(id),
                    timeout_ms,
                });
            }
        }
        Ok(())
    }

    /// Reopens the same port (a serial device path) and initialises again. Goals become the present
    /// positions: the robot holds where it is.
    pub fn reconnect(&mut self) -> Result<()> {
        self.connected = false;
        self.port.reopen()?;
        self.init()
    }

    /// Initialises again on the same port, without reopening it: clears a tripped bus watchdog
    /// (after [`TwinError::BusWatchdog`]) and re-arms it, rewrites and verifies the limits. Goals
    /// become the present positions: the robot holds where it is.
    pub fn reinit(&mut self) -> Result<()> {
        self.init()
    }

    /// Replaces the port (e.g. a new pipe to a restarted emulator) and initialises again.
    pub fn reconnect_with(&mut self, port: P) -> Result<()> {
        self.port = port;
        self.init()
    }

    /// False after the port went away, until a reconnect.
    pub fn connected(&self) -> bool {
        self.connected
    }
    pub fn stats(&self) -> SerialStats {
        self.stats
    }
    pub fn config(&self) -> &SerialBusConfig {
        &self.cfg
    }
    pub fn port(&self) -> &P {
        &self.port
    }
    pub fn port_mut(&mut self) -> &mut P {
        &mut self.port
    }

    /// Goal positions (steps) that the next cycle will send.
    pub fn goals_steps(&self) -> &[i32; ACTUATOR_COUNT] {
        &self.goals
    }

    fn port_name(&self) -> String {
        self.port.name().to_owned()
    }

    fn send(&mut self) -> Result<()> {
        if !self.connected {
            return Err(TwinError::PortGone {
                port: self.port_name(),
                reason: "not connected".into(),
            });
        }
        let r = self.port.write_all(&self.tx, self.cfg.write_timeout);
        if let Err(TwinError::PortGone { .. }) = r {
            self.connected = false;
        }
        r?;
        self.last_send = Some(Instant::now());
        self.stats.bytes_out += self.tx.len() as u64;
        Ok(())
    }

    /// Receives the next status packet; `id` and `expected` are for error messages.
    fn recv_status(&mut self, id: u8, expected: &str) -> Result<(u8, u8, Vec<u8>)> {
        let deadline = Instant::now() + self.cfg.status_timeout;
        let mut received = 0usize;
        let mut noise = None;
        loop {
            while let Some(r) = self.decoder.next_packet() {
                match r {
                    Ok(Packet::Status { id, error, params }) => return Ok((id, error, params)),
                    Ok(Packet::Instruction { .. }) => {} // our own echo on a half-duplex adapter
                    Err(source @ crate::dxl::FrameError::BadCrc { .. }) => {
                        // A frame was there but damaged: fail fast so the caller can retry.
                        self.stats.line_errors += 1;
                        return Err(TwinError::Frame {
                            port: self.port_name(),
                            expected: format!("{expected} from id {id}"),
                            source,
                        });
                    }
                    Err(source) => {
                        // A false header in line noise: skip it, remember it for the timeout message.
                        self.stats.line_errors += 1;
                        noise = Some(source);
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                self.stats.line_errors += 1;
                if let Some(source) = noise {
                    return Err(TwinError::Frame {
                        port: self.port_name(),
                        expected: format!("{expected} from id {id}"),
                        source,
                    });
                }
                if let Some(crate::dxl::FrameError::Truncated { needed, got }) =
                    self.decoder.partial_frame()
                {
                    return Err(TwinError::ShortFrame {
                        port: self.port_name(),
                        id,
                        name: name_of_id(id),
                        expected: expected.into(),
                        needed,
                        got,
                    });
                }
                return Err(TwinError::Timeout {
                    port: self.port_name(),
                    id,
                    name: name_of_id(id),
                    expected: expected.into(),
                    waited_ms: self.cfg.status_timeout.as_millis() as u64,
                    received,
                    skipped: self.decoder.skipped_bytes(),
                });
            }
            let n = match self.port.read(&mut self.rx, deadline - now) {
                Ok(n) => n,
                Err(e) => {
                    if let TwinError::PortGone { .. } = e {
                        self.connected = false;
                    }
                    return Err(e);
                }
            };
            received += n;
            self.stats.bytes_in += n as u64;
            self.decoder.push(&self.rx[..n]);
        }
    }

    /// Receives the status of `id` and checks id and result fault; returns (error byte, params).
    fn expect_status(&mut self, id: u8, expected: &str) -> Result<(u8, Vec<u8>)> {
        let (got, error, params) = self.recv_status(id, expected)?;
        if got != id
            && self.ids.iter().position(|&x| x == got) > self.ids.iter().position(|&x| x == id)
        {
            // A node later in the chain answered: `id` is missing.
            self.stats.line_errors += 1;
            return Err(TwinError::NoReply {
                port: self.port_name(),
                id,
                name: name_of_id(id),
                expected: expected.into(),
                answered: got,
            });
        }
        if got != id {
            self.stats.line_errors += 1;
            return Err(TwinError::UnexpectedReply {
                port: self.port_name(),
                expected: format!("{expected} from id {id}"),
                got: format!("status from id {got}"),
            });
        }
        if let Some(fault) = ResultFault::from_error_byte(error) {
            return Err(TwinError::Status {
                id,
                name: name_of_id(id),
                expected: expected.into(),
                fault,
            });
        }
        Ok((error, params))
    }

    /// Drains the line until quiet (bounded), then forgets the decoder's buffer.
    fn resync(&mut self) -> Result<()> {
        let until = Instant::now() + self.cfg.status_timeout;
        while Instant::now() < until {
            match self.port.read(&mut self.rx, self.cfg.drain_quiet) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) => {
                    if let TwinError::PortGone { .. } = e {
                        self.connected = false;
                    }
                    return Err(e);
                }
            }
        }
        self.decoder.clear();
        Ok(())
    }

    /// One request/reply exchange with retries: `build` writes the request into `tx`.
    fn transact(
        &mut self,
        id: u8,
        expected: &str,
        build: &dyn Fn(&mut Vec<u8>) -> std::result::Result<(), crate::dxl::FrameError>,
    ) -> Result<(u8, Vec<u8>)> {
        let mut attempt = 0;
        loop {
            self.tx.clear();
            build(&mut self.tx).map_err(|source| TwinError::Frame {
                port: self.port_name(),
                expected: expected.into(),
                source,
            })?;
            self.send()?;
            match self.expect_status(id, expected) {
                Ok(r) => return Ok(r),
                Err(e) if retryable(&e) && attempt < self.cfg.retries => {
                    attempt += 1;
                    self.stats.retries += 1;
                    self.resync()?;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Pings one node.
    pub fn ping(&mut self, id: u8) -> Result<PingStatus> {
        let (error, params) = self.transact(id, "ping status", &|b| ins::ping(b, id))?;
        let p = Packet::Status { id, error, params };
        ins::parse_ping_status(&p).map_err(|e| TwinError::UnexpectedReply {
            port: self.port_name(),
            expected: "ping status with model and firmware".into(),
            got: e.to_string(),
        })
    }

    /// Reads a register of one node.
    pub fn read_field(&mut self, id: u8, field: Field) -> Result<Vec<u8>> {
        let expected = format!(
            "read of {} ({} bytes at {})",
            field.name, field.size, field.addr
        );
        let (_, params) =
            self.transact(id, &expected, &|b| ins::read(b, id, field.addr, field.size))?;
        if params.len() != usize::from(field.size) {
            return Err(TwinError::UnexpectedReply {
                port: self.port_name(),
                expected,
                got: format!("{} bytes", params.len()),
            });
        }
        Ok(params)
    }

    /// Writes a register of one node (absolute value: retried on line errors).
    pub fn write_field(&mut self, id: u8, field: Field, data: &[u8]) -> Result<()> {
        let expected = format!("write of {} at {}", field.name, field.addr);
        self.transact(id, &expected, &|b| ins::write(b, id, field.addr, data))
            .map(|_| ())
    }

    /// Reboots one node (clears its hardware error), then enables its torque again.
    pub fn reboot(&mut self, id: u8) -> Result<()> {
        self.tx.clear();
        ins::reboot(&mut self.tx, id).map_err(|source| TwinError::Frame {
            port: self.port_name(),
            expected: "reboot".into(),
            source,
        })?;
        self.send()?;
        self.expect_status(id, "reboot status")?;
        if let Some(k) = self.ids.iter().position(|&x| x == id) {
            self.hw_bits[k] = 0;
            // A reboot may restore the node's defaults: limits first (torque is off after it).
            let (lo, hi) = self.calibration.range_steps(k).unwrap_or((0, 0));
            let mut lim = hi.to_le_bytes().to_vec();
            lim.extend_from_slice(&lo.to_le_bytes());
            self.write_field(id, ct::POSITION_LIMITS, &lim)?;
            self.verify_position_limits(k)?;
            let (v, a) = self.limits[k].to_wire();
            let mut d = a.to_le_bytes().to_vec();
            d.extend_from_slice(&v.to_le_bytes());
            self.write_field(id, ct::PROFILE_ACCELERATION, &d)?;
            self.write_field(id, ct::TORQUE_ENABLE, &[1])?;
            self.write_field(id, ct::GOAL_POSITION, &self.goals[k].to_le_bytes())?;
            if !self.watchdog_armed {
                return Ok(());
            }
            return self.write_field(id, ct::BUS_WATCHDOG, &[self.cfg.bus_watchdog_register()]);
        }
        self.write_field(id, ct::TORQUE_ENABLE, &[1])
    }

    fn sync_write_u8(&mut self, field: Field, value: u8) -> Result<()> {
        self.tx.clear();
        let data = [value];
        let ids = self.ids;
        self.encode_sync_write(
            field.addr,
            1,
            ids.iter().map(|&id| (id, &data[..])),
            field.name,
        )?;
        self.send()
    }

    fn write_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
        // Profile Acceleration (108) and Profile Velocity (112) are contiguous: one 8-byte record each.
        let records: Vec<[u8; 8]> = limits
            .iter()
            .map(|l| {
                let (v, a) = l.to_wire();
                let mut r = [0u8; 8];
                r[..4].copy_from_slice(&a.to_le_bytes());
                r[4..].copy_from_slice(&v.to_le_bytes());
                r
            })
            .collect();
        self.tx.clear();
        let ids = self.ids;
        self.encode_sync_write(
            ct::PROFILE_ACCELERATION.addr,
            8,
            ids.iter().zip(&records).map(|(&id, r)| (id, &r[..])),
            "profile limits",
        )?;
        self.send()
    }

    /// Appends one sync write to `tx`; a framing error names the port and what was being sent.
    fn encode_sync_write<'a>(
        &mut self,
        addr: u16,
        len: u16,
        records: impl IntoIterator<Item = (u8, &'a [u8])>,
        what: &str,
    ) -> Result<()> {
        ins::sync_write(&mut self.tx, addr, len, records, &mut self.scratch).map_err(|source| {
            TwinError::Frame {
                port: self.port_name(),
                expected: what.into(),
                source,
            }
        })
    }

    fn encode_goals(&mut self) -> Result<()> {
        let recs: [[u8; 4]; ACTUATOR_COUNT] = std::array::from_fn(|k| self.goals[k].to_le_bytes());
        let ids = self.ids;
        self.encode_sync_write(
            ct::GOAL_POSITION.addr,
            4,
            ids.iter().zip(&recs).map(|(&id, r)| (id, &r[..])),
            "goal positions",
        )
    }

    fn encode_block_read(&mut self) -> Result<()> {
        let ids = self.ids;
        ins::sync_read(&mut self.tx, ct::CYCLE_READ_ADDR, ct::CYCLE_READ_LEN, &ids).map_err(
            |source| TwinError::Frame {
                port: self.port_name(),
                expected: "cycle read".into(),
                source,
            },
        )
    }

    /// Receives the 32 statuses of a cycle read into `block`.
    fn collect_block(&mut self) -> Result<()> {
        for k in 0..ACTUATOR_COUNT {
            let id = self.ids[k];
            let (error, params) = self.expect_status(id, "cycle read status (16 bytes at 120)")?;
            if params.len() != ct::CYCLE_READ_LEN as usize {
                self.stats.line_errors += 1;
                return Err(TwinError::UnexpectedReply {
                    port: self.port_name(),
                    expected: format!("16 data bytes from id {id}"),
                    got: format!("{} bytes", params.len()),
                });
            }
            self.block[k].copy_from_slice(&params);
            if error & ERROR_ALERT == 0 {
                self.hw_bits[k] = 0;
            } else if self.hw_bits[k] == 0 {
                self.hw_bits[k] = 0xFF; // alert seen; details read after the cycle
            }
        }
        Ok(())
    }

    /// Sends (unless `already_sent`) the cycle read and collects it, retrying on line errors.
    fn read_block_with_retries(&mut self, already_sent: bool) -> Result<()> {
        let mut sent = already_sent;
        let mut attempt = 0;
        loop {
            if !sent {
                self.tx.clear();
                self.encode_block_read()?;
                self.send()?;
            }
            match self.collect_block() {
                Ok(()) => return Ok(()),
                Err(e) if retryable(&e) && attempt < self.cfg.retries => {
                    attempt += 1;
                    self.stats.retries += 1;
                    self.resync()?;
                    sent = false;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Reads Hardware Error Status of alerted nodes; errors with the first faulted node.
    fn check_hardware(&mut self) -> Result<()> {
        for k in 0..ACTUATOR_COUNT {
            if self.hw_bits[k] == 0xFF {
                let id = self.ids[k];
                let bits = self
                    .read_field(id, ct::HARDWARE_ERROR_STATUS)?
                    .first()
                    .copied()
                    .unwrap_or(0);
                self.hw_bits[k] = if bits == 0 { 0xFF } else { bits };
            }
        }
        for (k, a) in self.state.actuators.iter_mut().enumerate() {
            a.fault = (self.hw_bits[k] != 0).then_some(ActuatorFault::Hardware {
                bits: self.hw_bits[k],
            });
        }
        match self.hw_bits.iter().position(|&b| b != 0) {
            Some(k) => Err(TwinError::Hardware {
                id: self.ids[k],
                name: ACTUATORS[k].name,
                bits: self.hw_bits[k],
            }),
            None => Ok(()),
        }
    }

    fn update_state(&mut self) {
        if self.cfg.clock == SerialClock::Device {
            let tick = CycleRecord::parse(&self.block[0]).tick_ms;
            if let Some(last) = self.last_tick {
                self.tick_ms += tick_delta_ms(last, tick);
            }
            self.last_tick = Some(tick % 32768);
        }
        let time_secs = match self.cfg.clock {
            SerialClock::Device => self.tick_ms as f64 * 1e-3,
            SerialClock::Lockstep => self.lockstep_us as f64 * 1e-6,
        };
        let actuators = (0..ACTUATOR_COUNT)
            .map(|k| {
                let r = CycleRecord::parse(&self.block[k]);
                let mut a = ActuatorState::from_steps(
                    k,
                    r.position_steps,
                    f64::from(r.velocity_steps_per_s),
                    self.goals[k],
                    r.moving,
                    &self.calibration,
                );
                a.fault = (self.hw_bits[k] != 0).then_some(ActuatorFault::Hardware {
                    bits: self.hw_bits[k],
                });
                a
            })
            .collect();
        self.state = BusState {
            time_secs,
            actuators,
        };
    }

    /// One control cycle: sync write of goals (+ clock advance in lock-step) + sync read, in one
    /// port write; then the state is updated.
    pub fn cycle(&mut self, dt_secs: f64) -> Result<()> {
        self.check_bus_watchdog()?;
        self.tx.clear();
        self.encode_goals()?;
        if self.cfg.clock == SerialClock::Lockstep {
            let dt_us = (dt_secs * 1e6).round().clamp(1.0, f64::from(u32::MAX)) as u32;
            ins::write(
                &mut self.tx,
                BROADCAST_ID,
                ct::SIM_ADVANCE_US.addr,
                &dt_us.to_le_bytes(),
            )
            .map_err(|source| TwinError::Frame {
                port: self.port_name(),
                expected: "advance".into(),
                source,
            })?;
            self.send_cycle_head()?;
            self.lockstep_us += u64::from(dt_us);
        } else {
            self.send_cycle_head()?;
        }
        self.read_block_with_retries(true)?;
        self.stats.cycles += 1;
        self.update_state();
        self.check_hardware()
    }

    fn send_cycle_head(&mut self) -> Result<()> {
        self.encode_block_read()?;
        self.decoder.clear();
        self.send()
    }

    fn send_goals_now(&mut self) -> Result<()> {
        self.tx.clear();
        self.encode_goals()?;
        self.send()
    }
}

impl<P: Port> FaceBus for SerialBus<P> {
    fn describe(&self) -> BusDescription {
        BusDescription {
            backend: format!("serial:{}", self.port.name()),
            actuators: &ACTUATORS,
            calibration: self.calibration.clone(),
            profile_limits: self.limits.clone(),
        }
    }
    fn calibration(&self) -> &Calibration {
        &self.calibration
    }
    fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
        cal.validate(&format!("serial:{}", self.port.name()))?;
        let ranges_changed =
            (0..ACTUATOR_COUNT).any(|k| cal.range_steps(k) != self.calibration.range_steps(k));
        self.calibration = cal;
        for k in 0..ACTUATOR_COUNT {
            self.set_goal(k, self.goals[k]);
        }
        if ranges_changed && self.connected {
            // EEPROM: torque off for the write and the read-back, then on again with the goals.
            self.sync_write_u8(ct::TORQUE_ENABLE, 0)?;
            let written = self.write_position_limits();
            self.sync_write_u8(ct::TORQUE_ENABLE, 1)?;
            self.send_goals_now()?;
            written?;
        }
        self.update_state_normalised();
        Ok(())
    }
    fn profile_limits(&self) -> &[ProfileLimits] {
        &self.limits
    }
    fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
        check_limits(limits)?;
        let l: Vec<ProfileLimits> = limits.iter().map(|l| l.sanitized()).collect();
        self.write_limits(&l)?;
        self.limits = l;
        Ok(())
    }
    fn command(&mut self, cmd: &Command) -> Result<CommandReport> {
        // Convert everything first, then commit: a command is applied whole or not at all.
        let mut goals = self.goals;
        for &(i, v) in cmd.targets() {
            let g = goals.get_mut(i).ok_or(TwinError::BadIndex { index: i })?;
            *g =
                self.calibration
                    .normalised_to_steps(i, v)
                    .ok_or_else(|| TwinError::NotFinite {
                        name: ACTUATORS[i].name,
                        id: ACTUATORS[i].node_id(),
                        value: v,
                    })?;
        }
        for (k, g) in goals.into_iter().enumerate() {
            self.set_goal(k, g);
        }
        let goals = self.goals;
        for (a, g) in self.state.actuators.iter_mut().zip(goals) {
            a.goal_steps = g;
        }
        Ok(CommandReport::default())
    }
    fn state(&self) -> &BusState {
        &self.state
    }
    fn step(&mut self, dt_secs: f64) -> Result<()> {
        check_dt(dt_secs)?;
        self.cycle(dt_secs)
    }
    fn stop(&mut self, mode: StopMode) -> Result<()> {
        match mode {
            StopMode::Hold => {
                // From received position and velocity: clamped like every goal (set_goal).
                let holds: Vec<i32> = self
                    .state
                    .actuators
                    .iter()
                    .enumerate()
                    .map(|(k, a)| {
                        let s = ACTUATORS[k].si_per_step();
                        hold_goal_steps(
                            f64::from(a.position_steps),
                            a.velocity_si_per_s / s,
                            self.limits[k],
                        )
                        .unwrap_or(a.position_steps)
                    })
                    .collect();
                for (k, g) in holds.into_iter().enumerate() {
                    self.set_goal(k, g);
                }
            }
            StopMode::Neutral => {
                for k in 0..ACTUATOR_COUNT {
                    self.set_goal(k, self.calibration.neutral_steps(k));
                }
            }
        }
        let goals = self.goals;
        for (a, g) in self.state.actuators.iter_mut().zip(goals) {
            a.goal_steps = g;
        }
        // Stopping goes out at once, not at the next cycle.
        self.send_goals_now()
    }
}

impl<P: Port> SerialBus<P> {
    fn update_state_normalised(&mut self) {
        for a in self.state.actuators.iter_mut() {
            a.normalised = self.calibration.to_normalised(a.index, a.position_si);
        }
    }
}

impl<P: Port> Drop for SerialBus<P> {
    /// Brings the robot to the safe state (brake and hold) before the port closes; the armed bus
    /// watchdog then keeps it stopped. Nothing is reported: there is nobody left to report to.
    fn drop(&mut self) {
        if self.connected {
            let _ = self.stop(StopMode::Hold);
        }
    }
}

/// Milliseconds from Realtime Tick `last` to `tick` (both wrap at 32768; any u16 is accepted:
/// they come off the wire).
pub fn tick_delta_ms(last: u16, tick: u16) -> u64 {
    let (last, tick) = (u32::from(last % 32768), u32::from(tick % 32768));
    u64::from((tick + 32768 - last) % 32768)
}

/// What one node's 16-byte cycle-read block says, decoded from received bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CycleRecord {
    pub tick_ms: u16,
    pub moving: bool,
    pub velocity_steps_per_s: i32,
    pub position_steps: i32,
}

impl CycleRecord {
    /// Decodes a cycle-read block (any bytes; short input reads as zeros).
    pub fn parse(block: &[u8]) -> Self {
        Self {
            tick_ms: ct::le_u16(block, ct::cycle_offset(ct::REALTIME_TICK)),
            moving: block
                .get(ct::cycle_offset(ct::MOVING))
                .is_some_and(|&b| b != 0),
            velocity_steps_per_s: ct::le_i32(block, ct::cycle_offset(ct::PRESENT_VELOCITY)),
            position_steps: ct::le_i32(block, ct::cycle_offset(ct::PRESENT_POSITION)),
        }
    }
}
