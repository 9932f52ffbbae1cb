//! The safety layer between callers and every backend: [`Safe<B>`] wraps any [`FaceBus`] and
//! - rejects a command containing NaN or infinity, naming the actuator; nothing of it is applied;
//! - clamps every value to the calibrated range `[0, 1]`, then enforces the coupling limits
//!   ([`crate::coupling`]: antagonistic pairs, region budgets), and reports every change it made;
//! - limits speed and acceleration: it sets the backends' trapezoidal profiles to at most the
//!   configured limits (the rated ones by default) and never lets a caller raise them; the report of
//!   each command carries the profile's predicted arrival time;
//! - validates every calibration it is given ([`Calibration::validate`]) before the backend sees it;
//! - watches each actuator make progress: one that stays further than the stall tolerance from
//!   its goal without moving (by more than the progress tolerance) for longer than the stall time
//!   is *stalled* (pressed against something, or jammed): it is told to hold where it is and a
//!   [`SafetyEvent::Stall`] is reported. A slow actuator that still moves is not stalled;
//! - runs a watchdog on the bus's clock that guards the *host* going silent, not a move in progress:
//!   it is fed by every command, and while the host waits on a commanded move (until the predicted
//!   arrival, and for as long as an actuator still moves toward its goal). Only when the face has
//!   been at rest with no new command for longer than the timeout does it send the face to neutral
//!   ([`SafetyEvent::WatchdogNeutral`]);
//! - escalates bus faults: a hardware error, a lost port or a tripped device watchdog latches the
//!   emergency stop at once; any other failed cycle (timeout, missing reply, CRC, status error)
//!   latches it after `max_consecutive_bus_failures` in a row. Each failed cycle is reported
//!   ([`SafetyEvent::BusFault`]);
//! - has a latching emergency stop: the robot is brought to the configured safe state
//!   ([`SafetyConfig::safe_state`], hold by default) and commands and homing are refused until
//!   [`Safe::reset_emergency_stop`].
//!
//! Every event is kept ([`Safe::events`]) until the caller takes them ([`Safe::take_events`]): a
//! data collection marks the samples during which any happened (they are not `ok`).
//!
//! It behaves the same on the twin and on the real bus because it only uses the `FaceBus` interface
//! and bus time. What it cannot do: act when nobody calls it. A host process that dies or hangs is
//! caught on the robot by the device-side Bus Watchdog that [`crate::SerialBus`] arms.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};

use crate::bus::{
    BusDescription, BusState, Clamped, Command, CommandReport, FaceBus, StopMode, check_dt,
    check_limits, rated_limits,
};
use crate::calibration::Calibration;
use crate::coupling::CouplingLimits;
use crate::error::{Result, TwinError};
use crate::profile::{ProfileLimits, Trapezoid};

/// When an actuator counts as stalled: short of its goal by more than `tolerance_normalised`,
/// and not moving by more than `progress_normalised`, for `time_secs`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StallConfig {
    /// Distance from the goal (normalised: a fraction of the calibrated span) that counts as not
    /// there yet.
    pub tolerance_normalised: f64,
    /// Movement (normalised) that counts as progress.
    pub progress_normalised: f64,
    /// How long it may make no progress short of its goal before it is stalled (bus time, s).
    pub time_secs: f64,
}

impl Default for StallConfig {
    fn default() -> Self {
        Self {
            tolerance_normalised: 0.02,
            progress_normalised: 0.002,
            time_secs: 0.1,
        }
    }
}

/// Settings of the safety layer.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetyConfig {
    /// Watchdog timeout in bus time (s): how long the face may rest with no new command after a
    /// move has ended; `None` disables it.
    pub watchdog_timeout_secs: Option<f64>,
    /// Upper bounds for the profile limits (32 entries); default: the rated limits.
    pub max_limits: Vec<ProfileLimits>,
    /// Stall detection; `None` disables it.
    pub stall: Option<StallConfig>,
    /// Failed cycles in a row (timeouts, missing replies, line errors) that latch the emergency
    /// stop. Hardware errors, a lost port and a tripped device watchdog latch it at once.
    pub max_consecutive_bus_failures: u32,
    /// What the emergency stop does: brake and hold (default) or go to neutral.
    pub safe_state: StopMode,
    /// Coupling limits enforced on every command.
    pub coupling: CouplingLimits,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            watchdog_timeout_secs: Some(0.5),
            max_limits: rated_limits(),
            stall: Some(StallConfig::default()),
            max_consecutive_bus_failures: 3,
            safe_state: StopMode::Hold,
            coupling: CouplingLimits::default(),
        }
    }
}

/// Something the safety layer did on its own, or a fault it saw.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyEvent {
    /// The watchdog sent the face to neutral: the host was silent with the face at rest.
    WatchdogNeutral { at_secs: f64, silent_for_secs: f64 },
    /// An actuator made no progress toward its goal; it was told to hold where it is.
    Stall {
        at_secs: f64,
        index: usize,
        name: &'static str,
        /// Its goal, and where it is (normalised).
        goal_normalised: f64,
        position_normalised: f64,
        /// For how long it had made no progress (s).
        for_secs: f64,
    },
    /// A control cycle failed (the bus error, and how many failed in a row).
    BusFault {
        at_secs: f64,
        consecutive: u32,
        error: String,
    },
    /// The emergency stop latched.
    EmergencyStop { at_secs: f64, reason: String },
    /// The emergency stop was reset.
    EmergencyStopReset { at_secs: f64 },
}

impl std::fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SafetyEvent::WatchdogNeutral {
                at_secs,
                silent_for_secs,
            } => write!(
                f,
                "watchdog at {at_secs:.3} s: host silent for {silent_for_secs:.3} s, face sent to neutral"
            ),
            SafetyEvent::Stall {
                at_secs,
                name,
                goal_normalised,
                position_normalised,
                for_secs,
                ..
            } => write!(
                f,
                "stall at {at_secs:.3} s: {name} stuck at {position_normalised:.4} short of its goal \
                 {goal_normalised:.4} for {for_secs:.3} s; holding it there"
            ),
            SafetyEvent::BusFault {
                at_secs,
                consecutive,
                error,
            } => write!(
                f,
                "bus fault at {at_secs:.3} s ({consecutive} in a row): {error}"
            ),
            SafetyEvent::EmergencyStop { at_secs, reason } => {
                write!(f, "emergency stop at {at_secs:.3} s: {reason}")
            }
            SafetyEvent::EmergencyStopReset { at_secs } => {
                write!(f, "emergency stop reset at {at_secs:.3} s")
            }
        }
    }
}

/// Faults that latch the emergency stop at once.
fn latches_at_once(e: &TwinError) -> bool {
    matches!(
        e,
        TwinError::Hardware { .. } | TwinError::PortGone { .. } | TwinError::BusWatchdog { .. }
    )
}

/// Per-actuator progress record for stall detection.
#[derive(Clone, Copy, Debug)]
struct Follow {
    /// Position and bus time of the last progress (or of the last new goal).
    progress_steps: i32,
    progress_secs: f64,
    goal_steps: i32,
    stalled: bool,
}

/// Safety wrapper around a backend.
#[derive(Debug)]
pub struct Safe<B: FaceBus> {
    inner: B,
    cfg: SafetyConfig,
    /// Bus time from which the watchdog counts: the last command, the predicted end of the move,
    /// or the last step during which an actuator still moved.
    quiet_since_secs: f64,
    watchdog_tripped: bool,
    estop: Option<String>,
    events: Vec<SafetyEvent>,
    /// The normalised goals this layer last sent (for the coupling limits).
    goals: [f64; ACTUATOR_COUNT],
    follow: Vec<Follow>,
    consecutive_failures: u32,
}

impl<B: FaceBus> Safe<B> {
    /// Wraps `inner`, lowering its profile limits to `cfg.max_limits` where they are higher.
    pub fn new(mut inner: B, cfg: SafetyConfig) -> Result<Self> {
        check_limits(&cfg.max_limits)?;
        cfg.coupling.validate()?;
        let limits: Vec<ProfileLimits> = inner
            .profile_limits()
            .iter()
            .zip(&cfg.max_limits)
            .map(|(a, b)| a.min(*b))
            .collect();
        inner.set_profile_limits(&limits)?;
        let now = inner.time_secs();
        let mut s = Self {
            inner,
            cfg,
            quiet_since_secs: now,
            watchdog_tripped: false,
            estop: None,
            events: vec![],
            goals: [0.0; ACTUATOR_COUNT],
            follow: vec![],
            consecutive_failures: 0,
        };
        s.resync_from_state();
        Ok(s)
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
    /// Feeds the watchdog: the host is alive and deliberately holding the face where it is (e.g.
    /// while a camera takes a picture). A host that stops calling anything is still caught.
    pub fn keep_alive(&mut self) {
        self.quiet_since_secs = self.quiet_since_secs.max(self.inner.time_secs());
    }

    /// Indices of the actuators held after a stall (cleared when commanded again).
    pub fn stalled(&self) -> Vec<usize> {
        (0..self.follow.len())
            .filter(|&i| self.follow[i].stalled)
            .collect()
    }

    /// Goals and progress records from the backend's state: at creation, after a reset and after
    /// a new calibration.
    fn resync_from_state(&mut self) {
        let state = self.inner.state();
        let cal = self.inner.calibration();
        self.follow = (0..ACTUATOR_COUNT)
            .map(|i| {
                let (pos, goal) = state
                    .actuators
                    .get(i)
                    .map_or((0, 0), |a| (a.position_steps, a.goal_steps));
                Follow {
                    progress_steps: pos,
                    progress_secs: state.time_secs,
                    goal_steps: goal,
                    stalled: false,
                }
            })
            .collect();
        for (i, g) in self.goals.iter_mut().enumerate() {
            if let Some(a) = state.actuators.get(i) {
                *g = cal.steps_to_normalised(i, a.goal_steps).clamp(0.0, 1.0);
            }
        }
    }

    /// Latches the emergency stop: the robot goes to the configured safe state; commands and
    /// homing are refused until reset. Returns the backend's error if it could not be reached
    /// (the latch holds anyway).
    pub fn emergency_stop(&mut self, reason: &str) -> Result<()> {
        if self.estop.is_none() {
            self.estop = Some(reason.to_owned());
            self.events.push(SafetyEvent::EmergencyStop {
                at_secs: self.inner.time_secs(),
                reason: reason.to_owned(),
            });
        }
        let r = self.inner.stop(self.cfg.safe_state);
        self.after_backend_goals();
        r
    }

    /// Releases a latched emergency stop. The actuators stay where they are until the next command;
    /// the watchdog restarts from now and the failure count from zero.
    pub fn reset_emergency_stop(&mut self) {
        if self.estop.take().is_some() {
            self.events.push(SafetyEvent::EmergencyStopReset {
                at_secs: self.inner.time_secs(),
            });
        }
        self.quiet_since_secs = self.inner.time_secs();
        self.watchdog_tripped = false;
        self.consecutive_failures = 0;
        self.resync_from_state();
    }

    fn refuse_if_stopped(&self) -> Result<()> {
        match &self.estop {
            Some(reason) => Err(TwinError::EmergencyStop {
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Validates and clamps a command without sending it: NaN/inf rejected, values clamped to
    /// `[0, 1]`, then the coupling limits applied against the goals already sent.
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
        let mut goals = self.goals;
        let mut commanded = [false; ACTUATOR_COUNT];
        for &(i, v) in cmd.targets() {
            let c = v.clamp(0.0, 1.0);
            if c != v {
                clamped.push(Clamped {
                    index: i,
                    name: ACTUATORS[i.min(ACTUATOR_COUNT - 1)].name.to_owned(),
                    requested: v,
                    applied: c,
                    rule: Clamped::RANGE.into(),
                });
            }
            if let (Some(g), Some(m)) = (goals.get_mut(i), commanded.get_mut(i)) {
                *g = c;
                *m = true;
            }
        }
        let neutral = self.inner.calibration().neutral_command();
        for c in self.cfg.coupling.apply(&mut goals, &neutral, &commanded)? {
            match clamped.iter_mut().find(|x| x.index == c.index) {
                Some(x) => {
                    x.applied = c.applied;
                    x.rule = format!("{}, then {}", x.rule, c.rule);
                }
                None => clamped.push(c),
            }
        }
        let mut seen = [false; ACTUATOR_COUNT];
        let mut targets = vec![];
        for &(i, _) in cmd.targets().iter().rev() {
            if let Some(s) = seen.get_mut(i)
                && !*s
            {
                *s = true;
                targets.push((i, goals[i]));
            }
        }
        targets.reverse();
        Ok((Command::indexed(&targets)?, clamped))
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
                let goal = f64::from(cal.normalised_to_steps(i, v)?);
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

    /// Sends an already checked command and records it (goals, watchdog, stall flags).
    fn send(&mut self, safe: &Command) -> Result<f64> {
        let arrival = self.arrival_secs(safe);
        self.inner.command(safe)?;
        for &(i, v) in safe.targets() {
            if let Some(g) = self.goals.get_mut(i) {
                *g = v;
            }
            if let Some(f) = self.follow.get_mut(i) {
                f.stalled = false;
            }
        }
        self.quiet_since_secs = self.inner.time_secs() + arrival;
        self.watchdog_tripped = false;
        Ok(arrival)
    }

    /// After the backend chose goals by itself (hold, neutral): the coupling record follows them.
    fn after_backend_goals(&mut self) {
        let state = self.inner.state();
        let cal = self.inner.calibration();
        for (i, g) in self.goals.iter_mut().enumerate() {
            if let Some(a) = state.actuators.get(i) {
                *g = cal.to_normalised(i, a.position_si).clamp(0.0, 1.0);
            }
        }
        self.quiet_since_secs = self.inner.time_secs();
    }

    /// A failed cycle: counted, reported, escalated.
    fn on_bus_error(&mut self, e: &TwinError) {
        self.consecutive_failures += 1;
        let now = self.inner.time_secs();
        self.events.push(SafetyEvent::BusFault {
            at_secs: now,
            consecutive: self.consecutive_failures,
            error: e.to_string(),
        });
        if self.estop.is_none()
            && (latches_at_once(e)
                || self.consecutive_failures >= self.cfg.max_consecutive_bus_failures.max(1))
        {
            let reason = if latches_at_once(e) {
                e.to_string()
            } else {
                format!(
                    "{} failed bus cycles in a row; last: {e}",
                    self.consecutive_failures
                )
            };
            // The safe state may be unreachable (port gone): then the device watchdog stops it.
            let _ = self.emergency_stop(&reason);
        }
    }

    /// Steps until every actuator is at rest *on its goal* (within the stall tolerance), or until
    /// a stall was reported, or `timeout_secs` of bus time passed. Returns whether all arrived.
    /// Unlike [`crate::bus::run_until_settled`], an actuator that stopped short of its goal (jammed,
    /// against a stop) is not taken as settled: the wait lasts until the stall detection decides.
    pub fn run_until_arrived(&mut self, dt_secs: f64, timeout_secs: f64) -> Result<bool> {
        let t0 = self.time_secs();
        let stall = self.cfg.stall.unwrap_or_default();
        loop {
            self.step(dt_secs)?;
            if self.follow.iter().any(|f| f.stalled) {
                return Ok(false);
            }
            let state = self.inner.state();
            let cal = self.inner.calibration();
            let on_goal = state.actuators.iter().all(|a| {
                let span = cal
                    .range_steps(a.index)
                    .map_or(1.0, |(lo, hi)| f64::from(hi) - f64::from(lo));
                (f64::from(a.goal_steps) - f64::from(a.position_steps)).abs()
                    <= stall.tolerance_normalised * span
            });
            if !state.any_moving() && on_goal {
                return Ok(true);
            }
            if self.time_secs() - t0 >= timeout_secs {
                return Ok(false);
            }
        }
    }

    /// Stall detection, after a successful step.
    fn check_following(&mut self) -> Result<()> {
        let now = self.inner.time_secs();
        let Some(stall) = self.cfg.stall else {
            return Ok(());
        };
        let mut holds = vec![];
        {
            let state = self.inner.state();
            let cal = self.inner.calibration();
            for (i, f) in self.follow.iter_mut().enumerate() {
                let Some(a) = state.actuators.get(i) else {
                    continue;
                };
                let span = cal
                    .range_steps(i)
                    .map_or(1.0, |(lo, hi)| f64::from(hi) - f64::from(lo));
                let moved = f64::from(a.position_steps) - f64::from(f.progress_steps);
                if a.goal_steps != f.goal_steps || moved.abs() > stall.progress_normalised * span {
                    // A new goal, or progress: the clock restarts from here.
                    f.goal_steps = a.goal_steps;
                    f.progress_steps = a.position_steps;
                    f.progress_secs = now;
                    continue;
                }
                let short = (f64::from(a.goal_steps) - f64::from(a.position_steps)).abs()
                    > stall.tolerance_normalised * span;
                if short && !f.stalled && now - f.progress_secs >= stall.time_secs {
                    f.stalled = true;
                    holds.push((
                        i,
                        cal.steps_to_normalised(i, a.position_steps),
                        cal.steps_to_normalised(i, a.goal_steps),
                        now - f.progress_secs,
                    ));
                }
            }
        }
        for (i, position_normalised, goal_normalised, for_secs) in holds {
            self.events.push(SafetyEvent::Stall {
                at_secs: now,
                index: i,
                name: ACTUATORS[i].name,
                goal_normalised,
                position_normalised,
                for_secs,
            });
            // Stop pushing: hold where it is (inside the calibrated range).
            let hold = position_normalised.clamp(0.0, 1.0);
            self.inner.command(&Command::single(i, hold)?)?;
            self.goals[i] = hold;
        }
        Ok(())
    }

    fn run_watchdog(&mut self) -> Result<()> {
        let now = self.inner.time_secs();
        // Fed while the host waits on a commanded move: as long as something still moves (and is
        // not a stalled actuator), the face is not at rest.
        let moving = self
            .inner
            .state()
            .actuators
            .iter()
            .any(|a| a.moving && !self.follow.get(a.index).is_some_and(|f| f.stalled));
        if moving {
            self.quiet_since_secs = self.quiet_since_secs.max(now);
        }
        if let Some(timeout) = self.cfg.watchdog_timeout_secs
            && self.estop.is_none()
            && !self.watchdog_tripped
            && now - self.quiet_since_secs > timeout
        {
            self.inner.home()?;
            self.goals = self.inner.calibration().neutral_command();
            self.watchdog_tripped = true;
            self.events.push(SafetyEvent::WatchdogNeutral {
                at_secs: now,
                silent_for_secs: now - self.quiet_since_secs,
            });
        }
        Ok(())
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
    /// Validated here first: a calibration outside the rated range (plus margin), or with a
    /// neutral outside its range, never reaches the backend.
    fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
        cal.validate("calibration given to the safety layer")?;
        self.inner.set_calibration(cal)?;
        self.resync_from_state();
        Ok(())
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
        let arrival = self.send(&safe)?;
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
            self.on_bus_error(&e);
            return Err(e);
        }
        self.consecutive_failures = 0;
        self.check_following()?;
        self.run_watchdog()
    }
    fn stop(&mut self, mode: StopMode) -> Result<()> {
        if mode == StopMode::Neutral {
            self.refuse_if_stopped()?;
        }
        let r = self.inner.stop(mode);
        self.after_backend_goals();
        if mode == StopMode::Neutral {
            self.goals = self.inner.calibration().neutral_command();
        }
        r
    }
    fn home(&mut self) -> Result<CommandReport> {
        self.refuse_if_stopped()?;
        let cmd = Command::all(&self.inner.calibration().neutral_command());
        let arrival = self.send(&cmd)?;
        Ok(CommandReport {
            clamped: vec![],
            arrival_secs: Some(arrival),
        })
    }
}
