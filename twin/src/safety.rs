//! The safety layer between callers and every backend: [`Safe<B>`] wraps any [`FaceBus`] and
//! - rejects a command containing NaN or infinity, naming the actuator; nothing of it is applied;
//! - clamps every value to the calibrated range `[0, 1]` and reports what it clamped;
//! - limits speed and acceleration: it sets the backends' trapezoidal profiles to at most the
//!   configured limits (the rated ones by default) and never lets a caller raise them; the report of
//!   each command carries the profile's predicted arrival time;
//! - runs a watchdog on the bus's clock: when no command arrives within the timeout it sends the
//!   face to neutral (until the next command);
//! - has a latching emergency stop: brake and hold, refuse commands until `reset_emergency_stop`.
//!   An actuator hardware error latches it too.
//!
//! It behaves the same on the twin and on the real bus because it only uses the `FaceBus` interface
//! and bus time.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};

use crate::bus::{
    BusDescription, BusState, Clamped, Command, CommandReport, FaceBus, StopMode, check_dt,
    check_limits, rated_limits,
};
use crate::calibration::Calibration;
use crate::error::{Result, TwinError};
use crate::profile::{ProfileLimits, Trapezoid};

/// Settings of the safety layer.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Watchdog timeout in bus time (s); `None` disables it.
    pub watchdog_timeout_secs: Option<f64>,
    /// Upper bounds for the profile limits (32 entries); default: the rated limits.
    pub max_limits: Vec<ProfileLimits>,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            watchdog_timeout_secs: Some(0.5),
            max_limits: rated_limits(),
        }
    }
}

/// Something the safety layer did on its own.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyEvent {
    /// The watchdog sent the face to neutral.
    WatchdogNeutral { at_secs: f64, silent_for_secs: f64 },
    /// The emergency stop latched.
    EmergencyStop { at_secs: f64, reason: String },
    /// The emergency stop was reset.
    EmergencyStopReset { at_secs: f64 },
}

/// Safety wrapper around a backend.
#[derive(Debug)]
pub struct Safe<B: FaceBus> {
    inner: B,
    cfg: SafetyConfig,
    last_command_secs: f64,
    watchdog_tripped: bool,
    estop: Option<String>,
    events: Vec<SafetyEvent>,
}

impl<B: FaceBus> Safe<B> {
    /// Wraps `inner`, lowering its profile limits to `cfg.max_limits` where they are higher.
    pub fn new(mut inner: B, cfg: SafetyConfig) -> Result<Self> {
        check_limits(&cfg.max_limits)?;
        let limits: Vec<ProfileLimits> = inner
            .profile_limits()
            .iter()
            .zip(&cfg.max_limits)
            .map(|(a, b)| a.min(*b))
            .collect();
        inner.set_profile_limits(&limits)?;
        let last_command_secs = inner.time_secs();
        Ok(Self {
            inner,
            cfg,
            last_command_secs,
            watchdog_tripped: false,
            estop: None,
            events: vec![],
        })
    }

    pub fn inner(&self) -> &B {
        &self.inner
    }
    /// The backend, for backend-specific operations (e.g. `SerialBus::reconnect`).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
    pub fn into_inner(self) -> B {
        self.inner
    }
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// True while the watchdog holds the face at neutral (cleared by the next command).
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }
    /// The reason of the latched emergency stop, if latched.
    pub fn emergency_stopped(&self) -> Option<&str> {
        self.estop.as_deref()
    }
    /// Events so far (drained by `take_events`).
    pub fn events(&self) -> &[SafetyEvent] {
        &self.events
    }
    pub fn take_events(&mut self) -> Vec<SafetyEvent> {
        std::mem::take(&mut self.events)
    }

    /// Latches the emergency stop: brake and hold; commands and homing are refused until reset.
    pub fn emergency_stop(&mut self, reason: &str) -> Result<()> {
        if self.estop.is_none() {
            self.estop = Some(reason.to_owned());
            self.events.push(SafetyEvent::EmergencyStop {
                at_secs: self.inner.time_secs(),
                reason: reason.to_owned(),
            });
        }
        self.inner.stop(StopMode::Hold)
    }

    /// Releases a latched emergency stop. The actuators stay where they are until the next command;
    /// the watchdog restarts from now.
    pub fn reset_emergency_stop(&mut self) {
        if self.estop.take().is_some() {
            self.events.push(SafetyEvent::EmergencyStopReset {
                at_secs: self.inner.time_secs(),
            });
        }
        self.last_command_secs = self.inner.time_secs();
        self.watchdog_tripped = false;
    }

    fn refuse_if_stopped(&self) -> Result<()> {
        match &self.estop {
            Some(reason) => Err(TwinError::EmergencyStop {
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Validates and clamps a command without sending it.
    pub fn check(&self, cmd: &Command) -> Result<(Command, Vec<Clamped>)> {
        if let Some(&(i, value)) = cmd.targets().iter().find(|(_, v)| !v.is_finite()) {
            let spec = &ACTUATORS[i.min(ACTUATOR_COUNT - 1)];
            return Err(TwinError::NotFinite {
                name: spec.name,
                id: spec.node_id(),
                value,
            });
        }
        let mut clamped = vec![];
        let safe = cmd.map(|i, v| {
            let c = v.clamp(0.0, 1.0);
            if c != v {
                clamped.push(Clamped {
                    index: i,
                    name: ACTUATORS[i.min(ACTUATOR_COUNT - 1)].name.to_owned(),
                    requested: v,
                    applied: c,
                });
            }
            c
        });
        Ok((safe, clamped))
    }

    fn arrival_secs(&self, cmd: &Command) -> f64 {
        let state = self.inner.state();
        let limits = self.inner.profile_limits();
        let cal = self.inner.calibration();
        cmd.targets()
            .iter()
            .filter_map(|&(i, v)| {
                let a = state.actuators.get(i)?;
                let s = a.spec().si_per_step();
                let goal = f64::from(cal.normalised_to_steps(i, v));
                Some(
                    Trapezoid::plan(
                        f64::from(a.position_steps),
                        a.velocity_si_per_s / s,
                        goal,
                        *limits.get(i)?,
                    )
                    .duration(),
                )
            })
            .fold(0.0, f64::max)
    }
}

impl<B: FaceBus> FaceBus for Safe<B> {
    fn describe(&self) -> BusDescription {
        let mut d = self.inner.describe();
        d.backend = format!("safe({})", d.backend);
        d
    }
    fn calibration(&self) -> &Calibration {
        self.inner.calibration()
    }
    fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
        self.inner.set_calibration(cal)
    }
    fn profile_limits(&self) -> &[ProfileLimits] {
        self.inner.profile_limits()
    }
    /// Requested limits above the configured maxima are lowered to them.
    fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
        check_limits(limits)?;
        let l: Vec<ProfileLimits> = limits
            .iter()
            .zip(&self.cfg.max_limits)
            .map(|(a, b)| a.min(*b))
            .collect();
        self.inner.set_profile_limits(&l)
    }
    fn command(&mut self, cmd: &Command) -> Result<CommandReport> {
        self.refuse_if_stopped()?;
        let (safe, clamped) = self.check(cmd)?;
        let arrival = self.arrival_secs(&safe);
        self.inner.command(&safe)?;
        self.last_command_secs = self.inner.time_secs();
        self.watchdog_tripped = false;
        Ok(CommandReport {
            clamped,
            arrival_secs: Some(arrival),
        })
    }
    fn state(&self) -> &BusState {
        self.inner.state()
    }
    fn step(&mut self, dt_secs: f64) -> Result<()> {
        check_dt(dt_secs)?;
        if let Err(e) = self.inner.step(dt_secs) {
            if let TwinError::Hardware { .. } = e {
                let reason = e.to_string();
                let _ = self.emergency_stop(&reason);
            }
            return Err(e);
        }
        let now = self.inner.time_secs();
        if let Some(timeout) = self.cfg.watchdog_timeout_secs
            && self.estop.is_none()
            && !self.watchdog_tripped
            && now - self.last_command_secs > timeout
        {
            self.inner.home()?;
            self.watchdog_tripped = true;
            self.events.push(SafetyEvent::WatchdogNeutral {
                at_secs: now,
                silent_for_secs: now - self.last_command_secs,
            });
        }
        Ok(())
    }
    fn stop(&mut self, mode: StopMode) -> Result<()> {
        if mode == StopMode::Neutral {
            self.refuse_if_stopped()?;
        }
        self.last_command_secs = self.inner.time_secs();
        self.inner.stop(mode)
    }
    fn home(&mut self) -> Result<CommandReport> {
        self.refuse_if_stopped()?;
        let r = self.inner.home()?;
        self.last_command_secs = self.inner.time_secs();
        self.watchdog_tripped = false;
        Ok(r)
    }
}
