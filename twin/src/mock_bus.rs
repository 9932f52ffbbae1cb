//! [`MockBus`]: a backend for tests of the layers above the bus: an ideal stepper per actuator,
//! following the trapezoidal profile exactly, with optional hard stops and injectable hardware
//! faults. It implements [`FaceBus`] like every other backend, so the safety layer, calibration and
//! the contract suite run against it unchanged.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};

use crate::bus::{
    ActuatorFault, ActuatorState, BusDescription, BusState, Command, CommandReport, FaceBus,
    StopMode, check_dt, check_limits, rated_limits,
};
use crate::calibration::Calibration;
use crate::error::{Result, TwinError};
use crate::profile::{ProfileLimits, StepperBank};
use crate::steps::steps_from_f64;

/// A backend for tests of the layers above: an ideal stepper per actuator, following the
/// trapezoidal profile exactly, with optional hard stops and injectable hardware faults.
#[derive(Clone, Debug)]
pub struct MockBus {
    calibration: Calibration,
    limits: Vec<ProfileLimits>,
    bank: StepperBank,
    time_secs: f64,
    faults: Vec<Option<u8>>,
    state: BusState,
    commands: usize,
}

impl Default for MockBus {
    fn default() -> Self {
        Self::new()
    }
}

impl MockBus {
    /// At rest on the nominal neutral pose, nominal calibration, rated limits, no hard stops.
    pub fn new() -> Self {
        let calibration = Calibration::nominal();
        let limits = rated_limits();
        let start: Vec<i32> = (0..ACTUATOR_COUNT)
            .map(|i| calibration.neutral_steps(i))
            .collect();
        let bank = StepperBank::new(&start, &limits);
        let mut m = Self {
            calibration,
            limits,
            bank,
            time_secs: 0.0,
            faults: vec![None; ACTUATOR_COUNT],
            state: BusState {
                time_secs: 0.0,
                actuators: vec![],
            },
            commands: 0,
        };
        m.refresh();
        m
    }

    /// Mechanical end stops at each actuator's rated range (`min_si..max_si`), like the real face.
    pub fn with_rated_hard_stops(mut self) -> Self {
        for s in ACTUATORS.iter() {
            self.set_hard_stops_si(s.index, Some((s.min_si, s.max_si)));
        }
        self
    }

    /// Sets (or removes) mechanical end stops of actuator `index`, in SI.
    pub fn set_hard_stops_si(&mut self, index: usize, stops_si: Option<(f64, f64)>) {
        if let Some(spec) = ACTUATORS.get(index) {
            let s = spec.si_per_step();
            let stops =
                stops_si.and_then(|(a, b)| Some((steps_from_f64(a / s)?, steps_from_f64(b / s)?)));
            self.bank.set_hard_stops(index, stops);
            self.refresh();
        }
    }

    /// Makes actuator `index` report hardware error `bits` (0 clears).
    pub fn inject_hardware_error(&mut self, index: usize, bits: u8) {
        if let Some(f) = self.faults.get_mut(index) {
            *f = (bits != 0).then_some(bits);
        }
        self.refresh();
    }

    /// Puts every actuator at rest on its goal at once (see [`StepperBank::jump_to_goals`]).
    pub fn jump_to_goals(&mut self) {
        self.bank.jump_to_goals();
        self.refresh();
    }

    /// Number of `command` calls received.
    pub fn commands_received(&self) -> usize {
        self.commands
    }

    fn refresh(&mut self) {
        let actuators = (0..ACTUATOR_COUNT)
            .map(|i| {
                let s = self.bank.sample(i);
                let goal = self
                    .bank
                    .profile(i)
                    .map_or(s.position_steps, |p| p.goal_steps());
                let mut a = ActuatorState::from_steps(
                    i,
                    s.position_steps,
                    s.velocity_steps_per_s,
                    goal,
                    s.moving,
                    &self.calibration,
                );
                a.fault = self.faults[i].map(|bits| ActuatorFault::Hardware { bits });
                a
            })
            .collect();
        self.state = BusState {
            time_secs: self.time_secs,
            actuators,
        };
    }
}

impl FaceBus for MockBus {
    fn describe(&self) -> BusDescription {
        BusDescription {
            backend: "mock".into(),
            actuators: &ACTUATORS,
            calibration: self.calibration.clone(),
            profile_limits: self.limits.clone(),
        }
    }
    fn calibration(&self) -> &Calibration {
        &self.calibration
    }
    fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
        cal.validate("mock")?;
        self.calibration = cal;
        self.refresh();
        Ok(())
    }
    fn profile_limits(&self) -> &[ProfileLimits] {
        &self.limits
    }
    fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
        check_limits(limits)?;
        for (i, l) in limits.iter().enumerate() {
            self.bank.set_limits(i, *l);
        }
        self.limits = limits.iter().map(|l| l.sanitized()).collect();
        Ok(())
    }
    fn command(&mut self, cmd: &Command) -> Result<CommandReport> {
        self.commands += 1;
        // Convert everything first: a command is applied whole or not at all.
        let goals = cmd
            .targets()
            .iter()
            .map(|&(i, v)| match self.calibration.normalised_to_steps(i, v) {
                Some(g) => Ok((i, g)),
                None => {
                    let spec = &ACTUATORS[i.min(ACTUATOR_COUNT - 1)];
                    Err(TwinError::NotFinite {
                        name: spec.name,
                        id: spec.node_id(),
                        value: v,
                    })
                }
            })
            .collect::<Result<Vec<_>>>()?;
        for (i, g) in goals {
            self.bank.set_goal(i, g);
        }
        Ok(CommandReport::default())
    }
    fn state(&self) -> &BusState {
        &self.state
    }
    fn step(&mut self, dt_secs: f64) -> Result<()> {
        check_dt(dt_secs)?;
        self.bank.advance(dt_secs);
        self.time_secs += dt_secs;
        self.refresh();
        if let Some((i, ActuatorFault::Hardware { bits })) = self.state.first_fault() {
            return Err(TwinError::Hardware {
                id: ACTUATORS[i].node_id(),
                name: ACTUATORS[i].name,
                bits,
            });
        }
        Ok(())
    }
    fn stop(&mut self, mode: StopMode) -> Result<()> {
        match mode {
            StopMode::Hold => {
                for i in 0..ACTUATOR_COUNT {
                    if let Some(g) = self
                        .bank
                        .profile(i)
                        .and_then(|p| steps_from_f64(p.stopping_point_steps()))
                    {
                        self.bank.set_goal(i, g);
                    }
                }
                Ok(())
            }
            StopMode::Neutral => self.home().map(|_| ()),
        }
    }
}
