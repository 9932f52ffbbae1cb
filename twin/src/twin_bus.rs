//! [`TwinBus`]: the MuJoCo face twin behind the [`FaceBus`] trait (feature `sim`).
//!
//! The twin is built the way the real robot is: 32 open-loop steppers, each following the
//! trapezoidal profile of [`crate::profile`] (the same [`MockBus`] stepper model the other
//! backends are tested against), whose positions drive the position actuators of the MuJoCo
//! model through their linkages. So a twin trajectory and a real one follow the same timing, and
//! position feedback means the same thing on both: where the stepper is (steps), not where the
//! silicone ended up. What the skin did is read from [`TwinBus::sim`].
//!
//! Time: the bus clock is simulation time. [`FaceBus::step`] advances the steppers by `dt_secs`
//! and then the simulation by as many of its own (larger) time steps as fit, so the simulation
//! never runs ahead of the bus clock and lags it by less than one simulation step.
//!
//! For dataset generation, where only the end pose matters, [`TwinBus::settle_at_goals`] puts the
//! steppers on their goals at once and lets the skin settle, skipping the travel time.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
use facetwin_sim::{EquilibriumPredictor, FaceSim, SettleOptions, SettleReport};

use crate::bus::{BusDescription, BusState, Command, CommandReport, FaceBus, StopMode};
use crate::calibration::Calibration;
use crate::emulator::{KinematicActuators, VirtualActuators};
use crate::error::Result;
use crate::mock_bus::MockBus;
use crate::profile::{ProfileLimits, StepperSample};

/// A saved [`TwinBus`] state ([`TwinBus::save_state`]).
#[derive(Clone, Debug)]
pub struct TwinState {
    sim: facetwin_sim::SimState,
    steppers: MockBus,
}

/// The face twin as a bus.
pub struct TwinBus {
    steppers: MockBus,
    sim: FaceSim,
    sim_dt_secs: f64,
    hard_stops: Vec<Option<(f64, f64)>>,
}

impl TwinBus {
    /// Wraps a loaded simulation; steppers at rest on neutral, nominal calibration, rated limits,
    /// mechanical stops at the rated ranges (the MJCF's joint and control ranges), so `calibrate`
    /// finds them by feedback as on the real face.
    pub fn new(sim: FaceSim) -> Result<Self> {
        let sim_dt_secs = sim.model().ffi().opt.timestep;
        let hard_stops = ACTUATORS
            .iter()
            .map(|s| Some((s.min_si, s.max_si)))
            .collect();
        let mut bus = Self {
            steppers: MockBus::new(),
            sim,
            sim_dt_secs,
            hard_stops,
        };
        bus.reset()?;
        Ok(bus)
    }

    /// The simulation behind the bus (skin vertices, landmarks, rendering).
    pub fn sim(&self) -> &FaceSim {
        &self.sim
    }
    /// Mutable access (rendering needs it). Commands sent here bypass the steppers and are
    /// overwritten at the next [`FaceBus::step`].
    pub fn sim_mut(&mut self) -> &mut FaceSim {
        &mut self.sim
    }

    /// Mechanical end stops of actuator `index` (SI), where its stepper stalls, as on the real face.
    pub fn set_hard_stops_si(&mut self, index: usize, stops_si: Option<(f64, f64)>) {
        if let Some(slot) = self.hard_stops.get_mut(index) {
            *slot = stops_si;
        }
        self.steppers.set_hard_stops_si(index, stops_si);
    }

    /// Simulation and steppers back to the neutral rest pose at time 0 (calibration and limits kept).
    pub fn reset(&mut self) -> Result<()> {
        self.sim.reset();
        let cal = self.steppers.calibration().clone();
        let limits = self.steppers.profile_limits().to_vec();
        let mut steppers = MockBus::new();
        steppers.set_calibration(cal)?;
        steppers.set_profile_limits(&limits)?;
        for (i, stops) in self.hard_stops.iter().enumerate() {
            steppers.set_hard_stops_si(i, *stops);
        }
        self.steppers = steppers;
        self.steppers.home()?;
        self.drive_sim()?;
        Ok(())
    }

    /// The state to come back to with [`TwinBus::restore_state`]: the simulation's and the
    /// whole stepper model's (positions, goals, clock, and also calibration, limits and injected
    /// faults).
    pub fn save_state(&self) -> TwinState {
        TwinState {
            sim: self.sim.save_state(),
            steppers: self.steppers.clone(),
        }
    }

    /// Puts back a state saved by [`TwinBus::save_state`] of this bus.
    pub fn restore_state(&mut self, state: &TwinState) -> Result<()> {
        self.sim.restore_state(&state.sim)?;
        self.steppers = state.steppers.clone();
        Ok(())
    }

    /// Puts every stepper on its goal at once and steps the simulation until the skin is at rest
    /// (or out of budget). For dataset generation, where the trajectory does not matter.
    pub fn settle_at_goals(&mut self, opts: &SettleOptions) -> Result<SettleReport> {
        self.settle_at_goals_from(opts, None)
    }

    /// As [`TwinBus::settle_at_goals`], but the settle starts from the equilibrium `predictor`
    /// predicts for the goals (when it covers them): the same face, in fewer steps (see
    /// `facetwin_sim::EquilibriumPredictor`).
    pub fn settle_at_goals_warm(
        &mut self,
        opts: &SettleOptions,
        predictor: &EquilibriumPredictor,
    ) -> Result<SettleReport> {
        self.settle_at_goals_from(opts, Some(predictor))
    }

    fn settle_at_goals_from(
        &mut self,
        opts: &SettleOptions,
        predictor: Option<&EquilibriumPredictor>,
    ) -> Result<SettleReport> {
        self.steppers.jump_to_goals();
        self.drive_sim()?;
        if let Some(p) = predictor {
            self.sim.warm_start(p)?;
        }
        let report = self.sim.settle(opts)?;
        // The bus clock catches up with the simulation (the steppers are at rest meanwhile).
        let lag_secs = self.sim.time_secs() - self.steppers.state().time_secs;
        if lag_secs > 0.0 {
            self.steppers.step(lag_secs)?;
        }
        Ok(report)
    }

    /// Copies the stepper positions to the simulation's actuator targets.
    fn drive_sim(&mut self) -> Result<()> {
        let state = self.steppers.state();
        drive(&mut self.sim, |i| state.actuators[i].position_si)
    }
}

/// Sets the simulation's actuator targets to the stepper positions `position_si(i)` (SI, table
/// order), clamped to the model's (rated) ranges: steps round to within half a step of the ends.
fn drive(sim: &mut FaceSim, position_si: impl Fn(usize) -> f64) -> Result<()> {
    let targets: [f64; ACTUATOR_COUNT] = std::array::from_fn(|i| {
        let spec = &ACTUATORS[i];
        position_si(i).clamp(spec.min_si.min(spec.max_si), spec.min_si.max(spec.max_si))
    });
    sim.set_targets_si(&targets)?;
    Ok(())
}

/// Steps the simulation (in its own, larger time steps) up to `until_secs`, never past it by
/// more than half a step: the simulation follows the stepper clock.
fn catch_up(sim: &mut FaceSim, sim_dt_secs: f64, until_secs: f64) -> Result<()> {
    while sim.time_secs() + 0.5 * sim_dt_secs <= until_secs {
        sim.step()?;
    }
    Ok(())
}

/// The MuJoCo twin as the actuators of the device-side [`crate::emulator`]: the kinematic stepper
/// model moves the simulated linkages, so `facetwin emulate` serves a virtual robot whose skin
/// really moves. Feedback is the steppers' (as on the real robot); a simulation that diverges is
/// reset to neutral and reported as a hardware error (overload bit) until the node is rebooted.
pub struct TwinActuators {
    steppers: KinematicActuators,
    sim: FaceSim,
    sim_dt_secs: f64,
    time_secs: f64,
    diverged: bool,
}

impl TwinActuators {
    /// Steppers at neutral with stops at the rated ranges, driving `sim`.
    pub fn new(mut sim: FaceSim) -> Result<Self> {
        sim.reset();
        let sim_dt_secs = sim.model().ffi().opt.timestep;
        Ok(Self {
            steppers: KinematicActuators::new().with_rated_hard_stops(),
            sim,
            sim_dt_secs,
            time_secs: 0.0,
            diverged: false,
        })
    }

    /// The simulation (e.g. to render what the virtual robot looks like).
    pub fn sim(&self) -> &FaceSim {
        &self.sim
    }
}

impl VirtualActuators for TwinActuators {
    fn len(&self) -> usize {
        self.steppers.len()
    }
    fn set_goal(&mut self, index: usize, goal_steps: i32) {
        self.steppers.set_goal(index, goal_steps);
    }
    fn set_limits(&mut self, index: usize, limits: ProfileLimits) {
        self.steppers.set_limits(index, limits);
    }
    fn set_torque(&mut self, index: usize, on: bool) {
        self.steppers.set_torque(index, on);
    }
    fn advance(&mut self, dt_secs: f64) {
        self.steppers.advance(dt_secs);
        self.time_secs += dt_secs;
        let steppers = &self.steppers;
        let ok = drive(&mut self.sim, |i| {
            f64::from(steppers.sample(i).position_steps) * ACTUATORS[i].si_per_step()
        })
        .is_ok()
            && catch_up(&mut self.sim, self.sim_dt_secs, self.time_secs).is_ok();
        if !ok {
            self.diverged = true;
            self.sim.reset();
            self.time_secs = 0.0;
        }
    }
    fn sample(&self, index: usize) -> StepperSample {
        self.steppers.sample(index)
    }
    fn hardware_error(&self, _index: usize) -> u8 {
        if self.diverged { 0x20 } else { 0 }
    }
    fn reboot(&mut self, _index: usize) {
        self.diverged = false;
    }
}

impl FaceBus for TwinBus {
    fn describe(&self) -> BusDescription {
        BusDescription {
            backend: "twin".into(),
            ..self.steppers.describe()
        }
    }
    fn calibration(&self) -> &Calibration {
        self.steppers.calibration()
    }
    fn set_calibration(&mut self, cal: Calibration) -> Result<()> {
        self.steppers.set_calibration(cal)
    }
    fn profile_limits(&self) -> &[ProfileLimits] {
        self.steppers.profile_limits()
    }
    fn set_profile_limits(&mut self, limits: &[ProfileLimits]) -> Result<()> {
        self.steppers.set_profile_limits(limits)
    }
    fn command(&mut self, cmd: &Command) -> Result<CommandReport> {
        self.steppers.command(cmd)
    }
    fn state(&self) -> &BusState {
        self.steppers.state()
    }
    fn step(&mut self, dt_secs: f64) -> Result<()> {
        self.steppers.step(dt_secs)?;
        self.drive_sim()?;
        catch_up(
            &mut self.sim,
            self.sim_dt_secs,
            self.steppers.state().time_secs,
        )
    }
    fn stop(&mut self, mode: StopMode) -> Result<()> {
        self.steppers.stop(mode)
    }
}
