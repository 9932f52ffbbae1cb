//! The calibration procedure, as the paper describes it: home to neutral, sweep each actuator to
//! find its usable minimum and maximum (where position feedback stops following the commanded
//! motion, or a configured stop), and produce a [`Calibration`] with the robot's id and a date.
//!
//! [`calibrate`] is generic over [`FaceBus`], so the same code calibrates the twin, the real robot
//! over the serial bus, and the mock. It sweeps at a reduced speed and compares each sampled
//! position with the trapezoidal profile an unobstructed actuator would follow ([`StepperProfile`],
//! advanced by the bus's own clock); a following error beyond the tolerance means the actuator is
//! against a stop. When a sweep fails (an error from the bus, an actuator that does not settle), the
//! actuator is first brought back to its last good position (where it rested before the sweep) and
//! only then is the error reported: a failed sweep never leaves a goal beyond the rated range
//! pushing into the skin. The date is supplied by the caller: library code never reads the wall
//! clock.

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
use serde::{Deserialize, Serialize};

use crate::bus::{Command, FaceBus, run_until_settled};
use crate::calibration::{
    ActuatorCalibration, CALIBRATION_FORMAT_VERSION, CALIBRATION_MARGIN_FRACTION, Calibration,
    LimitSource, entry,
};
use crate::error::{Result, TwinError};
use crate::profile::{ProfileLimits, StepperProfile, move_time_secs};

/// Settings of the calibration sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationConfig {
    /// Control cycle used while calibrating (s).
    pub dt_secs: f64,
    /// Sweep speed and acceleration as a fraction of the bus's current limits.
    pub sweep_speed_fraction: f64,
    /// Configured stops: each actuator's rated range widened by this fraction of its span on each
    /// side, unless `stops_si` gives one. At most [`CALIBRATION_MARGIN_FRACTION`]: a wider sweep
    /// range is refused (the sweep calibration would not validate).
    pub margin_fraction: f64,
    /// Per-actuator configured stops in SI (32 entries, `None` = from the margin).
    pub stops_si: Vec<Option<(f64, f64)>>,
    /// Following error (steps) beyond which the actuator counts as stopped, on top of the
    /// allowance of two control cycles of travel at the current speed.
    pub follow_tolerance_steps: f64,
    /// Limits found by feedback are moved this many steps back toward neutral.
    pub backoff_steps: i32,
    /// Actuators to sweep (`None` = all); the others keep the bus's current calibration.
    pub only: Option<Vec<usize>>,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            dt_secs: 0.005,
            sweep_speed_fraction: 0.25,
            margin_fraction: CALIBRATION_MARGIN_FRACTION,
            stops_si: vec![None; ACTUATOR_COUNT],
            follow_tolerance_steps: 4.0,
            backoff_steps: 0,
            only: None,
        }
    }
}

/// Runs the calibration on `bus` and installs the result (`bus.set_calibration`). The bus's previous
/// profile limits are restored and it is left homed at neutral. `robot_id` and `date` go into the
/// file as given.
pub fn calibrate<B: FaceBus + ?Sized>(
    bus: &mut B,
    cfg: &CalibrationConfig,
    robot_id: &str,
    date: &str,
) -> Result<Calibration> {
    crate::bus::check_dt(cfg.dt_secs)?;
    let prev_cal = bus.calibration().clone();
    let prev_limits = bus.profile_limits().to_vec();
    let result = sweep_all(bus, cfg, robot_id, date, &prev_cal, &prev_limits);
    // Always restore speed limits; on failure restore the old calibration too.
    let restore_limits = bus.set_profile_limits(&prev_limits);
    match result {
        Ok(cal) => {
            restore_limits?;
            bus.set_calibration(cal.clone())?;
            bus.home()?;
            run_until_settled(bus, cfg.dt_secs, 10.0)?;
            Ok(cal)
        }
        Err(e) => {
            let _ = bus.set_calibration(prev_cal);
            Err(e)
        }
    }
}

fn sweep_all<B: FaceBus + ?Sized>(
    bus: &mut B,
    cfg: &CalibrationConfig,
    robot_id: &str,
    date: &str,
    prev_cal: &Calibration,
    prev_limits: &[ProfileLimits],
) -> Result<Calibration> {
    let dt = cfg.dt_secs;
    // The sweep calibration: normalised 0..1 spans the configured stops.
    let mut sweep = Calibration::from_si_ranges(
        robot_id,
        date,
        |spec| {
            let m = cfg.margin_fraction.max(0.0) * (spec.max_si - spec.min_si);
            cfg.stops_si
                .get(spec.index)
                .copied()
                .flatten()
                .unwrap_or((spec.min_si - m, spec.max_si + m))
        },
        LimitSource::ConfiguredStop,
    );
    sweep.backend = bus.describe().backend;
    bus.set_calibration(sweep.clone())?;

    // 1. Home to neutral.
    bus.home()?;
    let home_time = (0..ACTUATOR_COUNT)
        .map(|i| {
            move_time_secs(
                bus.state().actuators[i].position_steps,
                sweep.neutral_steps(i),
                prev_limits[i],
            )
        })
        .fold(0.0, f64::max);
    if !run_until_settled(bus, dt, home_time * 2.0 + 1.0)? {
        let (i, a) = bus
            .state()
            .actuators
            .iter()
            .enumerate()
            .find(|(_, a)| a.moving)
            .map_or((0, None), |(i, a)| (i, Some(*a)));
        return Err(TwinError::NotSettled {
            name: ACTUATORS[i].name,
            id: ACTUATORS[i].node_id(),
            goal_steps: sweep.neutral_steps(i),
            at_steps: a.map_or(0, |a| a.position_steps),
            within_secs: home_time * 2.0 + 1.0,
        });
    }
    let neutral: Vec<i32> = bus
        .state()
        .actuators
        .iter()
        .map(|a| a.position_steps)
        .collect();

    // 2. Sweep each actuator to each side at reduced speed.
    let sweep_limits: Vec<ProfileLimits> = prev_limits
        .iter()
        .map(|l| l.scaled(cfg.sweep_speed_fraction))
        .collect();
    bus.set_profile_limits(&sweep_limits)?;
    let mut out: Vec<ActuatorCalibration> = prev_cal.actuators.clone();
    let selected: Vec<usize> = cfg
        .only
        .clone()
        .unwrap_or_else(|| (0..ACTUATOR_COUNT).collect());
    for &i in &selected {
        let spec = ACTUATORS.get(i).ok_or(TwinError::BadIndex { index: i })?;
        let found = match sweep_both_sides(bus, cfg, &sweep, i, neutral[i], sweep_limits[i]) {
            Ok(found) => found,
            Err(e) => {
                // Last good position first, then the error: no goal beyond the rating stays active.
                return_to(bus, &sweep, i, neutral[i], sweep_limits[i], dt);
                return Err(e);
            }
        };
        let (mut lo, mut hi) = (found[0].0, found[1].0);
        if found[0].1 == LimitSource::Feedback {
            lo = (lo + cfg.backoff_steps).min(neutral[i]);
        }
        if found[1].1 == LimitSource::Feedback {
            hi = (hi - cfg.backoff_steps).max(neutral[i]);
        }
        if hi <= lo {
            return Err(TwinError::Calibration {
                name: spec.name,
                id: spec.node_id(),
                reason: format!("no usable range: min {lo} >= max {hi} steps"),
            });
        }
        out[i] = entry(i, lo, hi, neutral[i], (found[0].1, found[1].1));
    }
    for (i, e) in out.iter_mut().enumerate() {
        if !selected.contains(&i) {
            continue;
        }
        e.neutral_steps = neutral[i];
        e.neutral_si = f64::from(neutral[i]) * ACTUATORS[i].si_per_step();
    }
    let cal = Calibration {
        format_version: CALIBRATION_FORMAT_VERSION,
        robot_id: robot_id.to_owned(),
        date: date.to_owned(),
        backend: sweep.backend.clone(),
        actuators: out,
    };
    cal.validate("<calibration result>")?;
    Ok(cal)
}

/// Sweeps actuator `i` to each side and back to `neutral`; returns the limit found on each side.
fn sweep_both_sides<B: FaceBus + ?Sized>(
    bus: &mut B,
    cfg: &CalibrationConfig,
    sweep: &Calibration,
    i: usize,
    neutral: i32,
    limits: ProfileLimits,
) -> Result<[(i32, LimitSource); 2]> {
    let spec = &ACTUATORS[i];
    let mut found = [(0i32, LimitSource::Nominal); 2];
    for (side, target) in [0.0, 1.0].into_iter().enumerate() {
        found[side] = sweep_one(bus, cfg, sweep, i, neutral, target, limits)?;
        // Back to neutral before the other side.
        bus.command(&Command::single(i, sweep.steps_to_normalised(i, neutral))?)?;
        let back = move_time_secs(found[side].0, neutral, limits) * 2.0 + 1.0;
        if !run_until_settled(bus, cfg.dt_secs, back)? {
            return Err(TwinError::Calibration {
                name: spec.name,
                id: spec.node_id(),
                reason: "did not return to neutral".into(),
            });
        }
    }
    Ok(found)
}

/// After a failed sweep: commands actuator `i` back to `position_steps` (its last good position)
/// and waits (bounded) for it; if the bus cannot do that, it is told to hold where it is. Errors
/// here are not reported: the caller reports the error that caused the failure.
fn return_to<B: FaceBus + ?Sized>(
    bus: &mut B,
    sweep: &Calibration,
    i: usize,
    position_steps: i32,
    limits: ProfileLimits,
    dt_secs: f64,
) {
    let at = bus
        .state()
        .actuators
        .get(i)
        .map_or(position_steps, |a| a.position_steps);
    let within = move_time_secs(at, position_steps, limits) * 2.0 + 1.0;
    let back = Command::single(i, sweep.steps_to_normalised(i, position_steps))
        .and_then(|c| bus.command(&c))
        .and_then(|_| run_until_settled(bus, dt_secs, within));
    if !matches!(back, Ok(true)) {
        let _ = bus.stop(crate::bus::StopMode::Hold);
    }
}

/// Sweeps actuator `i` from rest at `start` toward normalised `target` of the sweep calibration;
/// returns where it stopped and why.
fn sweep_one<B: FaceBus + ?Sized>(
    bus: &mut B,
    cfg: &CalibrationConfig,
    sweep: &Calibration,
    i: usize,
    start: i32,
    target: f64,
    limits: ProfileLimits,
) -> Result<(i32, LimitSource)> {
    let spec = &ACTUATORS[i];
    let goal = sweep
        .normalised_to_steps(i, target)
        .ok_or(TwinError::BadIndex { index: i })?;
    let mut model = StepperProfile::new(start, limits);
    model.set_goal(goal);
    let bound = model.time_to_goal_secs() * 2.0 + 1.0;
    let t0 = bus.time_secs();
    let cmd = Command::single(i, target)?;
    loop {
        let before = bus.time_secs();
        // Re-sent every cycle: the command stream keeps a watchdog above us fed.
        bus.command(&cmd)?;
        bus.step(cfg.dt_secs)?;
        let now = bus.time_secs();
        model.advance(now - before);
        let a = bus.state().actuators[i];
        let expected = model.position_steps();
        let tol =
            cfg.follow_tolerance_steps + 2.0 * model.velocity_steps_per_s().abs() * cfg.dt_secs;
        if (f64::from(a.position_steps) - expected).abs() > tol {
            // Stop pushing: hold where it is.
            bus.command(&Command::single(
                i,
                sweep.steps_to_normalised(i, a.position_steps),
            )?)?;
            return Ok((a.position_steps, LimitSource::Feedback));
        }
        if !model.moving() && !a.moving {
            return Ok((a.position_steps, LimitSource::ConfiguredStop));
        }
        if now - t0 > bound {
            return Err(TwinError::NotSettled {
                name: spec.name,
                id: spec.node_id(),
                goal_steps: goal,
                at_steps: a.position_steps,
                within_secs: bound,
            });
        }
    }
}
