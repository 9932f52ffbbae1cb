//! The control interface: [`FaceBus`], the one trait that the twin, the real serial bus and the
//! mock all implement, and that everything above (safety, calibration, data generation, imitation)
//! is written against.
//!
//! Semantics shared by every backend:
//! - Commands are *normalised* (`0` = calibrated minimum, `1` = calibrated maximum, through the
//!   bus's [`Calibration`]); a backend converts them to motor steps. Backends refuse NaN (there is no
//!   step count for it) and apply any other value as given, except that the serial bus clamps every
//!   goal it writes to the calibrated step range; range clamping with a report, coupling limits and
//!   the watchdog are the job of [`crate::safety::Safe`]. The mock backend lives in
//!   [`crate::mock_bus`].
//! - [`FaceBus::command`] sets goals; they take effect in the next [`FaceBus::step`], which advances
//!   the bus by one control cycle of `dt_secs` (simulation time on the twin and the mock; on the
//!   serial bus one sync write + one sync read, with the device's clock).
//! - Every actuator follows the trapezoidal stepper profile ([`crate::profile`]) with the limits set by
//!   [`FaceBus::set_profile_limits`], so timing is the same on every backend.
//! - [`FaceBus::state`] is the latest sample, taken at the end of the last step.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS, ActuatorSpec, actuator_by_name};
use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::error::{Result, TwinError};
use crate::profile::ProfileLimits;

/// A normalised command for all actuators or a subset. Targets are `(index, value)`; a later entry
/// for the same index wins. Construction checks indices and names, not values (see `Safe`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    targets: Vec<(usize, f64)>,
}

impl Command {
    /// All 32 actuators.
    pub fn all(values: &[f64; ACTUATOR_COUNT]) -> Self {
        Self {
            targets: values.iter().copied().enumerate().collect(),
        }
    }

    /// All 32 actuators from a slice (must have exactly 32 values).
    pub fn from_slice(values: &[f64]) -> Result<Self> {
        if values.len() != ACTUATOR_COUNT {
            return Err(TwinError::WrongCount {
                what: "command",
                expected: ACTUATOR_COUNT,
                got: values.len(),
            });
        }
        Ok(Self {
            targets: values.iter().copied().enumerate().collect(),
        })
    }

    /// A named subset, e.g. `[("jaw_open", 0.8), ("eyes_pan", 0.5)]`.
    pub fn named(pairs: &[(&str, f64)]) -> Result<Self> {
        let targets = pairs
            .iter()
            .map(|(name, v)| {
                actuator_by_name(name)
                    .map(|a| (a.index, *v))
                    .ok_or_else(|| TwinError::UnknownActuator {
                        name: (*name).to_owned(),
                    })
            })
            .collect::<Result<_>>()?;
        Ok(Self { targets })
    }

    /// A subset by index.
    pub fn indexed(pairs: &[(usize, f64)]) -> Result<Self> {
        if let Some(&(index, _)) = pairs.iter().find(|(i, _)| *i >= ACTUATOR_COUNT) {
            return Err(TwinError::BadIndex { index });
        }
        Ok(Self {
            targets: pairs.to_vec(),
        })
    }

    /// One actuator.
    pub fn single(index: usize, value: f64) -> Result<Self> {
        Self::indexed(&[(index, value)])
    }

    /// The targets, `(index, normalised value)`.
    pub fn targets(&self) -> &[(usize, f64)] {
        &self.targets
    }

    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// The same command with every value replaced by `f(index, value)`.
    pub fn map(&self, mut f: impl FnMut(usize, f64) -> f64) -> Self {
        Self {
            targets: self.targets.iter().map(|&(i, v)| (i, f(i, v))).collect(),
        }
    }
}

/// One value that the safety layer changed: to keep it in the calibrated range, or within a
/// coupling limit ([`crate::coupling`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clamped {
    pub index: usize,
    pub name: String,
    pub requested: f64,
    pub applied: f64,
    /// Which rule changed it: [`Clamped::RANGE`], or a coupling rule's description.
    #[serde(default)]
    pub rule: String,
}

impl Clamped {
    /// The rule of a value clamped to the calibrated range `[0, 1]`.
    pub const RANGE: &'static str = "calibrated range [0, 1]";
}

/// What happened to a command.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CommandReport {
    /// Values clamped to the calibrated range (empty from a bare backend).
    pub clamped: Vec<Clamped>,
    /// Predicted time until every commanded actuator is at rest on its goal (s), from the profile.
    pub arrival_secs: Option<f64>,
}

/// How to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StopMode {
    /// Brake at full deceleration and hold where the actuators come to rest.
    Hold,
    /// Go to the neutral (home) pose.
    Neutral,
}

/// A fault an actuator reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActuatorFault {
    /// Hardware Error Status bits (see `error::describe_hardware_error`).
    Hardware { bits: u8 },
}

/// The state of one actuator.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorState {
    pub index: usize,
    /// Position reached (feedback), motor steps.
    pub position_steps: i32,
    /// Position reached in SI (m or rad).
    pub position_si: f64,
    /// Position reached, normalised through the bus's calibration.
    pub normalised: f64,
    /// Velocity in SI per second.
    pub velocity_si_per_s: f64,
    /// Goal the actuator is heading for, motor steps.
    pub goal_steps: i32,
    /// Still moving (profile running, or pressed against a stop short of its goal).
    pub moving: bool,
    pub fault: Option<ActuatorFault>,
}

impl ActuatorState {
    /// Fills the derived fields from steps through `cal`.
    pub fn from_steps(
        index: usize,
        position_steps: i32,
        velocity_steps_per_s: f64,
        goal_steps: i32,
        moving: bool,
        cal: &Calibration,
    ) -> Self {
        let spec = &ACTUATORS[index.min(ACTUATOR_COUNT - 1)];
        let position_si = f64::from(position_steps) * spec.si_per_step();
        Self {
            index,
            position_steps,
            position_si,
            normalised: cal.to_normalised(index, position_si),
            velocity_si_per_s: velocity_steps_per_s * spec.si_per_step(),
            goal_steps,
            moving,
            fault: None,
        }
    }

    pub fn spec(&self) -> &'static ActuatorSpec {
        &ACTUATORS[self.index.min(ACTUATOR_COUNT - 1)]
    }
}

/// A sample of the whole bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BusState {
    /// Time of the sample on the bus's own clock (s): simulation time, or the device clock.
    pub time_secs: f64,
    /// One entry per actuator, in table order.
    pub actuators: Vec<ActuatorState>,
}

impl BusState {
    /// Normalised positions of all actuators.
    pub fn normalised(&self) -> Vec<f64> {
        self.actuators.iter().map(|a| a.normalised).collect()
    }
    /// True if any actuator is moving.
    pub fn any_moving(&self) -> bool {
        self.actuators.iter().any(|a| a.moving)
    }
    /// The state of a named actuator.
    pub fn by_name(&self, name: &str) -> Option<&ActuatorState> {
        actuator_by_name(name).and_then(|s| self.actuators.get(s.index))
    }
    /// First actuator with a fault.
    pub fn first_fault(&self) -> Option<(usize, ActuatorFault)> {
        self.actuators
            .iter()
            .find_map(|a| a.fault.map(|f| (a.index, f)))
    }
}

/// What a bus is: its backend, actuator table, calibrated ranges and profile limits.
#[derive(Clone, Debug)]
pub struct BusDescription {
    /// e.g. `"mock"`, `"serial:/dev/ttyUSB0"`, `"twin"`.
    pub backend: String,
    pub actuators: &'static [ActuatorSpec],
    pub calibration: Calibration,
    pub profile_limits: Vec<ProfileLimits>,
}

/// The control interface of the face (twin, real robot, mock). Object safe: `Box<dyn FaceBus>` works.
pub trait FaceBus {
    /// Backend, actuator table, calibrated ranges, profile limits.
    fn describe(&self) -> BusDescription;
    /// The calibration normalised commands and states go through.
    fn calibration(&self) -> &Calibration;
    /// Replaces the calibration (e.g. after `calibrate`, or loaded from a file).
    fn set_calibration(&mut self, cal: Calibration) -> Result<()>;
    /// Current speed/acceleration limits per actuator.
    fn profile_limits(&self) -> &[ProfileLimits];
    /// Sets speed/acceleration limits (32 entries) for the actuators' profiles.
    fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()>;
    /// Sets goals (normalised) for the actuators in `cmd`; the others keep theirs.
    fn command(&mut self, cmd: &Command) -> Result<CommandReport>;
    /// Latest sample (taken at the end of the last step).
    fn state(&self) -> &BusState;
    /// Advances one control cycle of `dt_secs`.
    fn step(&mut self, dt_secs: f64) -> Result<()>;
    /// Stops: hold where the actuators can brake to, or go neutral.
    fn stop(&mut self, mode: StopMode) -> Result<()>;
    /// Goes to the neutral pose of the calibration.
    fn home(&mut self) -> Result<CommandReport> {
        let cmd = Command::all(&self.calibration().neutral_command());
        self.command(&cmd)
    }
    /// Time of the latest sample on the bus's clock (s).
    fn time_secs(&self) -> f64 {
        self.state().time_secs
    }
}

macro_rules! forward_face_bus {
    ($($t:tt)*) => {
        $($t)* {
            fn describe(&self) -> BusDescription {
                (**self).describe()
            }
            fn calibration(&self) -> &Calibration {
                (**self).calibration()
            }
            fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
                (**self).set_calibration(cal)
            }
            fn profile_limits(&self) -> &[ProfileLimits] {
                (**self).profile_limits()
            }
            fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
                (**self).set_profile_limits(limits)
            }
            fn command(&mut self, cmd: &Command) -> Result<CommandReport> {
                (**self).command(cmd)
            }
            fn state(&self) -> &BusState {
                (**self).state()
            }
            fn step(&mut self, dt_secs: f64) -> Result<()> {
                (**self).step(dt_secs)
            }
            fn stop(&mut self, mode: StopMode) -> Result<()> {
                (**self).stop(mode)
            }
            fn home(&mut self) -> Result<CommandReport> {
                (**self).home()
            }
        }
    };
}

forward_face_bus!(impl<B: FaceBus + ?Sized> FaceBus for Box<B>);
forward_face_bus!(impl<B: FaceBus + ?Sized> FaceBus for &mut B);

/// Steps `bus` by `dt_secs` until no actuator moves, or `timeout_secs` of bus time have passed.
/// Returns whether it settled.
pub fn run_until_settled<B: FaceBus + ?Sized>(
    bus: &mut B,
    dt_secs: f64,
    timeout_secs: f64,
) -> Result<bool> {
    let t0 = bus.time_secs();
    loop {
        bus.step(dt_secs)?;
        if !bus.state().any_moving() {
            return Ok(true);
        }
        if bus.time_secs() - t0 >= timeout_secs {
            return Ok(false);
        }
    }
}

/// Checks a time step.
pub fn check_dt(dt_secs: f64) -> Result<()> {
    if dt_secs.is_finite() && dt_secs > 0.0 {
        Ok(())
    } else {
        Err(TwinError::BadTimeStep { dt_secs })
    }
}

/// Checks a slice of 32 profile limits.
pub fn check_limits(limits: &[ProfileLimits]) -> Result<()> {
    if limits.len() != ACTUATOR_COUNT {
        return Err(TwinError::WrongCount {
            what: "profile limits",
            expected: ACTUATOR_COUNT,
            got: limits.len(),
        });
    }
    Ok(())
}

/// The rated profile limits of all actuators.
pub fn rated_limits() -> Vec<ProfileLimits> {
    ACTUATORS.iter().map(ProfileLimits::from_spec).collect()
}
