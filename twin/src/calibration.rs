//! Calibration, as the paper describes it: home to neutral, sweep each actuator to find its usable
//! minimum and maximum (where position feedback stops following the commanded motion, or a
//! configured stop), and write the result to a versioned JSON file with the robot's id and a date.
//! Normalisation `a = (a_real - min) / (max - min)` comes from that file everywhere: every backend
//! converts commands and states through its [`Calibration`].
//!
//! The procedure ([`calibrate`]) is generic over [`FaceBus`], so the same code calibrates the twin,
//! the real robot over the serial bus, and the mock. It sweeps at a reduced speed and compares each
//! sampled position with the trapezoidal profile an unobstructed actuator would follow
//! ([`StepperProfile`], advanced by the bus's own clock); a following error beyond the tolerance
//! means the actuator is against a stop. The date is supplied by the caller: library code never
//! reads the wall clock.

use std::path::Path;

use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
use serde::{Deserialize, Serialize};

use crate::bus::{Command, FaceBus, run_until_settled, steps_from_f64};
use crate::error::{Result, TwinError};
use crate::profile::{ProfileLimits, StepperProfile, move_time_secs};

/// Version of the calibration file format this crate writes and reads.
pub const CALIBRATION_FORMAT_VERSION: u32 = 1;

/// How a limit was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitSource {
    /// Taken from the actuator table (no sweep).
    Nominal,
    /// Position feedback stopped following: a mechanical stop (or the skin) holds the actuator there.
    Feedback,
    /// The sweep reached the configured stop without losing feedback.
    ConfiguredStop,
}

/// Calibrated range of one actuator. Steps are the truth; the SI values are derived (and checked).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorCalibration {
    pub name: String,
    pub node_id: u8,
    pub min_steps: i32,
    pub max_steps: i32,
    pub neutral_steps: i32,
    pub min_si: f64,
    pub max_si: f64,
    pub neutral_si: f64,
    pub min_source: LimitSource,
    pub max_source: LimitSource,
}

/// A calibration file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub format_version: u32,
    pub robot_id: String,
    /// Date string supplied by the caller (e.g. ISO 8601).
    pub date: String,
    /// Backend the calibration was made on (`describe().backend`).
    pub backend: String,
    pub actuators: Vec<ActuatorCalibration>,
}

fn entry(
    i: usize,
    min_steps: i32,
    max_steps: i32,
    neutral_steps: i32,
    sources: (LimitSource, LimitSource),
) -> ActuatorCalibration {
    let spec = &ACTUATORS[i];
    let s = spec.si_per_step();
    ActuatorCalibration {
        name: spec.name.to_owned(),
        node_id: spec.node_id(),
        min_steps,
        max_steps,
        neutral_steps,
        min_si: f64::from(min_steps) * s,
        max_si: f64::from(max_steps) * s,
        neutral_si: f64::from(neutral_steps) * s,
        min_source: sources.0,
        max_source: sources.1,
    }
}

impl Calibration {
    /// The actuator table's ranges (`min_si..max_si`, neutral), rounded to whole steps.
    pub fn nominal() -> Self {
        Self::from_si_ranges(
            "nominal",
            "",
            |spec| (spec.min_si, spec.max_si),
            LimitSource::Nominal,
        )
    }

    fn from_si_ranges(
        robot_id: &str,
        date: &str,
        range: impl Fn(&facetwin_mjcf::actuators::ActuatorSpec) -> (f64, f64),
        source: LimitSource,
    ) -> Self {
        let actuators = ACTUATORS
            .iter()
            .map(|spec| {
                let s = spec.si_per_step();
                let (lo, hi) = range(spec);
                entry(
                    spec.index,
                    steps_from_f64(lo / s),
                    steps_from_f64(hi / s),
                    steps_from_f64(spec.neutral_si() / s),
                    (source, source),
                )
            })
            .collect();
        Self {
            format_version: CALIBRATION_FORMAT_VERSION,
            robot_id: robot_id.to_owned(),
            date: date.to_owned(),
            backend: String::new(),
            actuators,
        }
    }

    fn get(&self, i: usize) -> Option<&ActuatorCalibration> {
        self.actuators.get(i)
    }

    /// Calibrated minimum of actuator `i` in SI.
    pub fn min_si(&self, i: usize) -> f64 {
        self.get(i).map_or(0.0, |c| c.min_si)
    }
    /// Calibrated maximum of actuator `i` in SI.
    pub fn max_si(&self, i: usize) -> f64 {
        self.get(i).map_or(1.0, |c| c.max_si)
    }

    /// `a = (a_real - min) / (max - min)` (not clamped).
    pub fn to_normalised(&self, i: usize, si: f64) -> f64 {
        let (lo, hi) = (self.min_si(i), self.max_si(i));
        if hi > lo { (si - lo) / (hi - lo) } else { 0.0 }
    }
    /// Inverse of [`Self::to_normalised`].
    pub fn to_si(&self, i: usize, normalised: f64) -> f64 {
        let (lo, hi) = (self.min_si(i), self.max_si(i));
        lo + normalised * (hi - lo)
    }
    /// Normalised command to motor steps (the only place commands become steps).
    pub fn normalised_to_steps(&self, i: usize, normalised: f64) -> i32 {
        let Some(c) = self.get(i) else { return 0 };
        let (lo, hi) = (f64::from(c.min_steps), f64::from(c.max_steps));
        steps_from_f64(lo + normalised * (hi - lo))
    }
    /// Motor steps to normalised.
    pub fn steps_to_normalised(&self, i: usize, steps: i32) -> f64 {
        self.get(i).map_or(0.0, |c| {
            let span = f64::from(c.max_steps) - f64::from(c.min_steps);
            if span > 0.0 {
                (f64::from(steps) - f64::from(c.min_steps)) / span
            } else {
                0.0
            }
        })
    }
    /// Neutral pose of actuator `i` in steps.
    pub fn neutral_steps(&self, i: usize) -> i32 {
        self.get(i).map_or(0, |c| c.neutral_steps)
    }
    /// Normalised neutral pose of all actuators.
    pub fn neutral_command(&self) -> [f64; ACTUATOR_COUNT] {
        let mut a = [0.0; ACTUATOR_COUNT];
        for (i, v) in a.iter_mut().enumerate() {
            *v = self.steps_to_normalised(i, self.neutral_steps(i));
        }
        a
    }

    /// Checks version, that there is one entry per actuator in table order with matching names and
    /// ids, `max > min`, and that SI values agree with the steps.
    pub fn validate(&self, path: &str) -> Result<()> {
        let bad = |reason: String| TwinError::CalibrationFile {
            path: path.to_owned(),
            reason,
        };
        if self.format_version != CALIBRATION_FORMAT_VERSION {
            return Err(bad(format!(
                "format version {} (this build reads {CALIBRATION_FORMAT_VERSION})",
                self.format_version
            )));
        }
        if self.actuators.len() != ACTUATOR_COUNT {
            return Err(bad(format!(
                "{} actuators, expected {ACTUATOR_COUNT}",
                self.actuators.len()
            )));
        }
        for (c, spec) in self.actuators.iter().zip(ACTUATORS.iter()) {
            if c.name != spec.name || c.node_id != spec.node_id() {
                return Err(bad(format!(
                    "entry {} is {:?} (id {}), expected {:?} (id {})",
                    spec.index,
                    c.name,
                    c.node_id,
                    spec.name,
                    spec.node_id()
                )));
            }
            if c.max_steps <= c.min_steps {
                return Err(bad(format!(
                    "{}: max {} <= min {} steps",
                    c.name, c.max_steps, c.min_steps
                )));
            }
            let s = spec.si_per_step();
            for (label, si, steps) in [
                ("min", c.min_si, c.min_steps),
                ("max", c.max_si, c.max_steps),
                ("neutral", c.neutral_si, c.neutral_steps),
            ] {
                if !si.is_finite() || (si / s - f64::from(steps)).abs() > 0.5 {
                    return Err(bad(format!(
                        "{}: {label}_si {si} does not match {label}_steps {steps}",
                        c.name
                    )));
                }
            }
        }
        Ok(())
    }

    /// JSON text (pretty).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(self).map_err(|e| TwinError::CalibrationFile {
            path: "<memory>".into(),
            reason: e.to_string(),
        })
    }

    /// Parses and validates JSON text.
    pub fn from_json(text: &str, path: &str) -> Result<Self> {
        let cal: Self = serde_json::from_str(text).map_err(|e| TwinError::CalibrationFile {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        cal.validate(path)?;
        Ok(cal)
    }

    /// Writes the file (through a temporary file and a rename, so a reader never sees half of it).
    pub fn save(&self, path: &Path) -> Result<()> {
        let p = path.display().to_string();
        self.validate(&p)?;
        let text = self.to_json()?;
        let tmp = path.with_extension("json.tmp");
        let io = |source| TwinError::Io {
            path: p.clone(),
            source,
        };
        std::fs::write(&tmp, text + "\n").map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<Self> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TwinError::Io {
            path: p.clone(),
            source,
        })?;
        Self::from_json(&text, &p)
    }
}

/// Settings of the calibration sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationConfig {
    /// Control cycle used while calibrating (s).
    pub dt_secs: f64,
    /// Sweep speed and acceleration as a fraction of the bus's current limits.
    pub sweep_speed_fraction: f64,
    /// Configured stops: each actuator's rated range widened by this fraction of its span on each
    /// side, unless `stops_si` gives one.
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
            margin_fraction: 0.1,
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
        let mut found = [(0i32, LimitSource::Nominal); 2];
        for (side, target) in [0.0, 1.0].into_iter().enumerate() {
            found[side] = sweep_one(bus, cfg, &sweep, i, neutral[i], target, sweep_limits[i])?;
            // Back to neutral before the other side.
            bus.command(&Command::single(
                i,
                sweep.steps_to_normalised(i, neutral[i]),
            )?)?;
            let back = move_time_secs(found[side].0, neutral[i], sweep_limits[i]) * 2.0 + 1.0;
            if !run_until_settled(bus, dt, back)? {
                return Err(TwinError::Calibration {
                    name: spec.name,
                    id: spec.node_id(),
                    reason: "did not return to neutral".into(),
                });
            }
        }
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
    let goal = sweep.normalised_to_steps(i, target);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_is_valid_and_round_trips() {
        let c = Calibration::nominal();
        c.validate("nominal").unwrap();
        let back = Calibration::from_json(&c.to_json().unwrap(), "mem").unwrap();
        assert_eq!(back, c);
        for (i, spec) in ACTUATORS.iter().enumerate() {
            let n = c.neutral_command()[i];
            assert!((n - spec.neutral).abs() < 1e-3, "{}", spec.name);
            assert!((c.to_normalised(i, c.to_si(i, 0.3)) - 0.3).abs() < 1e-12);
            assert_eq!(c.normalised_to_steps(i, 0.0), c.actuators[i].min_steps);
            assert_eq!(c.normalised_to_steps(i, 1.0), c.actuators[i].max_steps);
        }
    }

    #[test]
    fn validation_catches_errors() {
        let mut c = Calibration::nominal();
        c.format_version = 99;
        assert!(matches!(
            c.validate("x"),
            Err(TwinError::CalibrationFile { .. })
        ));
        let mut c = Calibration::nominal();
        c.actuators[3].max_steps = c.actuators[3].min_steps;
        assert!(c.validate("x").is_err());
        let mut c = Calibration::nominal();
        c.actuators[5].min_si += 0.001;
        assert!(c.validate("x").is_err());
        let mut c = Calibration::nominal();
        c.actuators.swap(0, 1);
        assert!(c.validate("x").is_err());
    }
}
