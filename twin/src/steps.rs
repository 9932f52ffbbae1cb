//! Conversions between real numbers and whole motor steps, shared by every module that has to
//! produce a step count (the calibration, the backends, the emulator). It depends on nothing else
//! in the crate, so both the bus and the calibration import it one way.
//!
//! A NaN has no step count: [`steps_from_f64`] returns `None` for it, and each caller decides what
//! that means (a rejected command, a hold where the actuator is). Infinite and huge values saturate
//! at the `i32` range; the wire clamps them further to the calibrated range.

use crate::profile::ProfileLimits;

/// Rounds to the nearest step, saturating at the `i32` range; `None` for NaN.
pub fn steps_from_f64(x: f64) -> Option<i32> {
    (!x.is_nan()).then(|| x.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32)
}

/// Goal (steps) for a hold: where an actuator at `position_steps` moving at `velocity_steps_per_s`
/// comes to rest braking at the profile's full deceleration. `None` if the inputs are NaN.
pub fn hold_goal_steps(
    position_steps: f64,
    velocity_steps_per_s: f64,
    limits: ProfileLimits,
) -> Option<i32> {
    let l = limits.sanitized();
    let p = position_steps
        + velocity_steps_per_s * velocity_steps_per_s.abs() / (2.0 * l.max_accel_steps_per_s2);
    steps_from_f64(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_has_no_step_count() {
        assert_eq!(steps_from_f64(f64::NAN), None);
        assert_eq!(steps_from_f64(1e9 * 1e9), Some(i32::MAX));
        assert_eq!(steps_from_f64(f64::NEG_INFINITY), Some(i32::MIN));
        assert_eq!(steps_from_f64(-2.5), Some(-3));
        let l = ProfileLimits {
            max_speed_steps_per_s: 1000.0,
            max_accel_steps_per_s2: 1000.0,
        };
        assert_eq!(hold_goal_steps(0.0, f64::NAN, l), None);
        assert_eq!(hold_goal_steps(100.0, 1000.0, l), Some(600));
    }
}
