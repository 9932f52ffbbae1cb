//! Trapezoidal stepper motion profile, shared by every layer that needs stepper timing.
//!
//! A stepper driver moves to a goal with bounded acceleration and a cruise speed: accelerate,
//! cruise, decelerate (a trapezoid in velocity; a triangle when the move is short). When the goal
//! changes mid-move, the driver replans from its current position *and velocity*: it first brakes if
//! it would overshoot or is moving away, then runs a new trapezoid. [`StepperProfile`] does exactly
//! that, in closed form: a plan is a few constant-acceleration segments evaluated at an absolute time
//! offset, so stepping with any `dt` sequence lands on the same positions (no integration drift).
//!
//! Users: the mock bus and the emulator's kinematic actuators (via [`StepperBank`]), the MuJoCo twin
//! (which sets its position servos to the profile's setpoint), the safety layer (hold = stop at the
//! braking point) and calibration (predicts where a following actuator must be). All of them use
//! the same limits, from [`ProfileLimits::from_spec`], so the twin and the real robot share timing.
//!
//! Units are motor steps and seconds.

use facetwin_mjcf::actuators::ActuatorSpec;
use serde::{Deserialize, Serialize};

/// Speed and acceleration limits of one actuator, in steps/s and steps/s².
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProfileLimits {
    pub max_speed_steps_per_s: f64,
    pub max_accel_steps_per_s2: f64,
}

impl ProfileLimits {
    /// The actuator's rated limits (`max_speed_si`, `max_accel_si`) converted to steps.
    pub fn from_spec(spec: &ActuatorSpec) -> Self {
        Self::from_si(spec, spec.max_speed_si, spec.max_accel_si)
    }

    /// Limits given in SI (m/s or rad/s, and per s²) for `spec`, converted to steps.
    pub fn from_si(spec: &ActuatorSpec, max_speed_si: f64, max_accel_si: f64) -> Self {
        let s = spec.si_per_step();
        Self {
            max_speed_steps_per_s: max_speed_si / s,
            max_accel_steps_per_s2: max_accel_si / s,
        }
        .sanitized()
    }

    /// Component-wise minimum (the stricter of two limits).
    pub fn min(self, other: Self) -> Self {
        Self {
            max_speed_steps_per_s: self.max_speed_steps_per_s.min(other.max_speed_steps_per_s),
            max_accel_steps_per_s2: self
                .max_accel_steps_per_s2
                .min(other.max_accel_steps_per_s2),
        }
        .sanitized()
    }

    /// Scales both limits by `factor` (0 < factor).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            max_speed_steps_per_s: self.max_speed_steps_per_s * factor,
            max_accel_steps_per_s2: self.max_accel_steps_per_s2 * factor,
        }
        .sanitized()
    }

    /// Replaces non-finite or non-positive values with 1 step/s (resp. 1 step/s²), so a plan always ends.
    pub fn sanitized(self) -> Self {
        let fix = |x: f64| if x.is_finite() && x > 0.0 { x } else { 1.0 };
        Self {
            max_speed_steps_per_s: fix(self.max_speed_steps_per_s),
            max_accel_steps_per_s2: fix(self.max_accel_steps_per_s2),
        }
    }

    /// Limits as whole steps/s and steps/s² for the wire (rounded up, at least 1).
    pub fn to_wire(self) -> (u32, u32) {
        let w = |x: f64| x.ceil().clamp(1.0, f64::from(u32::MAX)) as u32;
        (
            w(self.max_speed_steps_per_s),
            w(self.max_accel_steps_per_s2),
        )
    }

    /// Limits from wire values (0 means "no limit given": `fallback` is used).
    pub fn from_wire(speed: u32, accel: u32, fallback: Self) -> Self {
        Self {
            max_speed_steps_per_s: if speed == 0 {
                fallback.max_speed_steps_per_s
            } else {
                f64::from(speed)
            },
            max_accel_steps_per_s2: if accel == 0 {
                fallback.max_accel_steps_per_s2
            } else {
                f64::from(accel)
            },
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Segment {
    duration: f64,
    accel: f64,
}

/// A planned move: up to four constant-acceleration segments from `(p0, v0)` ending at rest at `goal`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trapezoid {
    p0: f64,
    v0: f64,
    goal: f64,
    segs: [Segment; 4],
    n: usize,
}

impl Trapezoid {
    /// Time-optimal plan (for the trapezoid family) from position `p0` moving at `v0` to rest at `goal`.
    pub fn plan(p0: f64, v0: f64, goal: f64, limits: ProfileLimits) -> Self {
        let l = limits.sanitized();
        let (vmax, a) = (l.max_speed_steps_per_s, l.max_accel_steps_per_s2);
        let mut t = Trapezoid {
            p0,
            v0,
            goal,
            segs: [Segment::default(); 4],
            n: 0,
        };
        let (mut p, mut v) = (p0, v0);
        let push = |t: &mut Trapezoid, duration: f64, accel: f64, p: &mut f64, v: &mut f64| {
            if duration > 0.0 && t.n < 4 {
                t.segs[t.n] = Segment { duration, accel };
                t.n += 1;
                *p += *v * duration + 0.5 * accel * duration * duration;
                *v += accel * duration;
            }
        };
        let d = goal - p;
        // 1. Moving away from the goal, or too fast to stop before it: brake to rest first.
        if v != 0.0 && (v * d < 0.0 || v * v / (2.0 * a) > d.abs() + 1e-9) {
            let acc = -v.signum() * a;
            push(&mut t, v.abs() / a, acc, &mut p, &mut v);
            v = 0.0;
        }
        let d = goal - p;
        if d == 0.0 && v == 0.0 {
            return t;
        }
        let dir = if d != 0.0 { d.signum() } else { v.signum() };
        let mut u = (v * dir).max(0.0);
        // 2. Faster than the (possibly lowered) speed limit: brake down to it.
        if u > vmax {
            push(&mut t, (u - vmax) / a, -dir * a, &mut p, &mut v);
            u = vmax;
            v = dir * vmax;
        }
        // 3. Accelerate to the peak speed, cruise, decelerate to rest at the goal.
        let dist = ((goal - p) * dir).max(0.0);
        let vp = (a * dist + 0.5 * u * u).sqrt().min(vmax).max(u);
        let d1 = (vp * vp - u * u) / (2.0 * a);
        let d3 = vp * vp / (2.0 * a);
        let dc = (dist - d1 - d3).max(0.0);
        push(&mut t, (vp - u) / a, dir * a, &mut p, &mut v);
        if vp > 0.0 {
            push(&mut t, dc / vp, 0.0, &mut p, &mut v);
        }
        push(&mut t, vp / a, -dir * a, &mut p, &mut v);
        t
    }

    /// Total duration of the plan (s).
    pub fn duration(&self) -> f64 {
        self.segs[..self.n].iter().map(|s| s.duration).sum()
    }

    /// Position and velocity `t` seconds into the plan; at rest on the goal once `t >= duration()`.
    pub fn sample(&self, t: f64) -> (f64, f64) {
        let (mut p, mut v) = (self.p0, self.v0);
        let mut rest = t.max(0.0);
        for s in &self.segs[..self.n] {
            if rest < s.duration {
                return (
                    p + v * rest + 0.5 * s.accel * rest * rest,
                    v + s.accel * rest,
                );
            }
            p += v * s.duration + 0.5 * s.accel * s.duration * s.duration;
            v += s.accel * s.duration;
            rest -= s.duration;
        }
        (self.goal, 0.0)
    }
}

/// One actuator's profile generator: a goal (steps), limits, and the plan being followed.
#[derive(Clone, Debug, PartialEq)]
pub struct StepperProfile {
    limits: ProfileLimits,
    goal: i32,
    plan: Trapezoid,
    t: f64,
}

impl StepperProfile {
    /// At rest at `position_steps`, goal = that position.
    pub fn new(position_steps: i32, limits: ProfileLimits) -> Self {
        let p = f64::from(position_steps);
        Self {
            limits: limits.sanitized(),
            goal: position_steps,
            plan: Trapezoid::plan(p, 0.0, p, limits),
            t: 0.0,
        }
    }

    fn replan(&mut self) {
        let (p, v) = self.plan.sample(self.t);
        self.plan = Trapezoid::plan(p, v, f64::from(self.goal), self.limits);
        self.t = 0.0;
    }

    /// Sets a new goal; replans from the current position and velocity if it changed.
    pub fn set_goal(&mut self, goal_steps: i32) {
        if goal_steps != self.goal {
            self.goal = goal_steps;
            self.replan();
        }
    }

    /// Changes the limits (takes effect immediately, from the current state).
    pub fn set_limits(&mut self, limits: ProfileLimits) {
        let limits = limits.sanitized();
        if limits != self.limits {
            self.limits = limits;
            self.replan();
        }
    }

    /// Puts the actuator at rest at `position_steps` (e.g. after a stall against a hard stop),
    /// keeping the goal: the next advance heads for the goal again from there.
    pub fn reset_to(&mut self, position_steps: f64) {
        self.plan = Trapezoid::plan(position_steps, 0.0, f64::from(self.goal), self.limits);
        self.t = 0.0;
    }

    /// Advances time by `dt_secs` (ignored unless finite and positive).
    pub fn advance(&mut self, dt_secs: f64) {
        if dt_secs.is_finite() && dt_secs > 0.0 {
            self.t += dt_secs;
        }
    }

    pub fn limits(&self) -> ProfileLimits {
        self.limits
    }
    pub fn goal_steps(&self) -> i32 {
        self.goal
    }
    /// Current position (steps, fractional).
    pub fn position_steps(&self) -> f64 {
        self.plan.sample(self.t).0
    }
    /// Current velocity (steps/s).
    pub fn velocity_steps_per_s(&self) -> f64 {
        self.plan.sample(self.t).1
    }
    /// True until the plan has reached the goal.
    pub fn moving(&self) -> bool {
        self.t < self.plan.duration()
    }
    /// Time left until at rest on the goal (s).
    pub fn time_to_goal_secs(&self) -> f64 {
        (self.plan.duration() - self.t).max(0.0)
    }
    /// Where the actuator comes to rest if it brakes now at full deceleration.
    pub fn stopping_point_steps(&self) -> f64 {
        let (p, v) = self.plan.sample(self.t);
        p + v * v.abs() / (2.0 * self.limits.max_accel_steps_per_s2)
    }
}

/// Duration of a move from rest at `from` to rest at `to` under `limits` (s).
pub fn move_time_secs(from_steps: i32, to_steps: i32, limits: ProfileLimits) -> f64 {
    Trapezoid::plan(f64::from(from_steps), 0.0, f64::from(to_steps), limits).duration()
}

/// A bank of stepper actuators: profile generators plus optional hard stops (mechanical end stops
/// where a real motor stalls). The kinematic model behind the mock bus and the emulator.
#[derive(Clone, Debug)]
pub struct StepperBank {
    profiles: Vec<StepperProfile>,
    hard_stops: Vec<Option<(i32, i32)>>,
    torque: Vec<bool>,
}

/// What one actuator of a [`StepperBank`] shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepperSample {
    pub position_steps: i32,
    pub velocity_steps_per_s: f64,
    pub moving: bool,
    /// Pressed against a hard stop short of its goal.
    pub stalled: bool,
}

impl StepperBank {
    /// One stepper per limit, at rest at `positions_steps`.
    pub fn new(positions_steps: &[i32], limits: &[ProfileLimits]) -> Self {
        let profiles = positions_steps
            .iter()
            .zip(limits)
            .map(|(&p, &l)| StepperProfile::new(p, l))
            .collect::<Vec<_>>();
        let n = profiles.len();
        Self {
            profiles,
            hard_stops: vec![None; n],
            torque: vec![true; n],
        }
    }

    pub fn len(&self) -> usize {
        self.profiles.len()
    }
    pub fn is_empty(&self) -> bool {
        self.profiles.is_empty()
    }

    /// Sets (or removes) the mechanical end stops of actuator `i` (steps, min <= max).
    pub fn set_hard_stops(&mut self, i: usize, stops: Option<(i32, i32)>) {
        if let Some(s) = self.hard_stops.get_mut(i) {
            *s = stops.map(|(a, b)| (a.min(b), a.max(b)));
        }
    }

    pub fn profile(&self, i: usize) -> Option<&StepperProfile> {
        self.profiles.get(i)
    }

    pub fn set_goal(&mut self, i: usize, goal_steps: i32) {
        if let (Some(p), Some(true)) = (self.profiles.get_mut(i), self.torque.get(i)) {
            p.set_goal(goal_steps);
        }
    }

    pub fn set_limits(&mut self, i: usize, limits: ProfileLimits) {
        if let Some(p) = self.profiles.get_mut(i) {
            p.set_limits(limits);
        }
    }

    /// Torque off: the actuator stops where it is and ignores goals until torque is back on.
    pub fn set_torque(&mut self, i: usize, on: bool) {
        if let (Some(p), Some(t)) = (self.profiles.get_mut(i), self.torque.get_mut(i)) {
            if !on {
                let here = p.position_steps().round();
                p.set_goal(here as i32);
                p.reset_to(here);
            }
            *t = on;
        }
    }

    pub fn torque(&self, i: usize) -> bool {
        self.torque.get(i).copied().unwrap_or(false)
    }

    /// Puts every actuator at rest on its goal at once (clamped to its hard stops): for the twin
    /// when only the end pose matters, not the trajectory.
    pub fn jump_to_goals(&mut self) {
        for (p, stops) in self.profiles.iter_mut().zip(&self.hard_stops) {
            let mut g = f64::from(p.goal_steps());
            if let Some((lo, hi)) = *stops {
                g = g.clamp(f64::from(lo), f64::from(hi));
            }
            p.reset_to(g);
        }
    }

    /// Advances every actuator by `dt_secs`; an actuator that runs into a hard stop stalls there.
    pub fn advance(&mut self, dt_secs: f64) {
        for (p, stops) in self.profiles.iter_mut().zip(&self.hard_stops) {
            p.advance(dt_secs);
            if let Some((lo, hi)) = *stops {
                let x = p.position_steps();
                let clamped = x.clamp(f64::from(lo), f64::from(hi));
                if clamped != x {
                    p.reset_to(clamped);
                }
            }
        }
    }

    /// What actuator `i` shows now.
    pub fn sample(&self, i: usize) -> StepperSample {
        let Some(p) = self.profiles.get(i) else {
            return StepperSample {
                position_steps: 0,
                velocity_steps_per_s: 0.0,
                moving: false,
                stalled: false,
            };
        };
        let mut x = p.position_steps();
        let mut v = p.velocity_steps_per_s();
        let mut stalled = false;
        if let Some(Some((lo, hi))) = self.hard_stops.get(i) {
            let c = x.clamp(f64::from(*lo), f64::from(*hi));
            let goal = p.goal_steps();
            stalled =
                (goal < *lo || goal > *hi) && (c - f64::from(goal.clamp(*lo, *hi))).abs() < 1.0;
            if c != x || stalled {
                v = 0.0;
            }
            x = c;
        }
        let position_steps = x.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        StepperSample {
            position_steps,
            velocity_steps_per_s: v,
            moving: p.moving() || stalled,
            stalled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: ProfileLimits = ProfileLimits {
        max_speed_steps_per_s: 1000.0,
        max_accel_steps_per_s2: 10000.0,
    };

    #[test]
    fn trapezoid_and_triangle_durations() {
        // 0 -> 1000: accel 0.1 s (50 steps), decel 0.1 s (50 steps), cruise 900 steps = 0.9 s.
        assert!((move_time_secs(0, 1000, L) - 1.1).abs() < 1e-9);
        // 0 -> 50: triangle, peak sqrt(a*d) = 707 steps/s, 2 * 0.0707 s.
        assert!((move_time_secs(0, 50, L) - 2.0 * (50.0f64 / 10000.0).sqrt()).abs() < 1e-9);
        assert_eq!(move_time_secs(5, 5, L), 0.0);
    }

    #[test]
    fn follows_limits_and_ends_on_goal() {
        let mut p = StepperProfile::new(0, L);
        p.set_goal(-1234);
        let dt = 1e-3;
        let (mut last_x, mut last_v) = (0.0, 0.0);
        while p.moving() {
            p.advance(dt);
            let (x, v) = (p.position_steps(), p.velocity_steps_per_s());
            assert!(v.abs() <= 1000.0 + 1e-6);
            assert!(((v - last_v) / dt).abs() <= 10000.0 + 1e-3);
            assert!(x <= last_x + 1e-9 && x >= -1234.0 - 1e-9);
            last_x = x;
            last_v = v;
        }
        assert_eq!(p.position_steps(), -1234.0);
    }

    #[test]
    fn replanning_reverses_smoothly_and_dt_independent() {
        let run = |dts: &[f64]| {
            let mut p = StepperProfile::new(0, L);
            p.set_goal(1000);
            for &dt in dts {
                p.advance(dt);
            }
            p.set_goal(-200);
            let (x0, v0) = (p.position_steps(), p.velocity_steps_per_s());
            let mut vmin = v0;
            while p.moving() {
                p.advance(0.001);
                vmin = vmin.min(p.velocity_steps_per_s());
                assert!(p.velocity_steps_per_s() <= v0 + 1e-9);
            }
            (x0, v0, vmin, p.position_steps())
        };
        let a = run(&[0.2]);
        let b = run(&[0.05; 4]);
        assert!((a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9);
        assert!(a.2 < 0.0 && a.3 == -200.0);
    }

    #[test]
    fn hard_stop_stalls() {
        let mut bank = StepperBank::new(&[0, 0], &[L, L]);
        bank.set_hard_stops(0, Some((-100, 300)));
        bank.set_goal(0, 500);
        bank.set_goal(1, 500);
        for _ in 0..2000 {
            bank.advance(0.001);
        }
        let s = bank.sample(0);
        assert_eq!((s.position_steps, s.moving, s.stalled), (300, true, true));
        assert_eq!(bank.sample(1).position_steps, 500);
        bank.set_goal(0, 0);
        for _ in 0..2000 {
            bank.advance(0.001);
        }
        assert_eq!(bank.sample(0).position_steps, 0);
        assert!(!bank.sample(0).moving);
    }

    #[test]
    fn stopping_point_is_where_hold_stops() {
        let mut p = StepperProfile::new(0, L);
        p.set_goal(100_000);
        p.advance(0.05);
        let s = p.stopping_point_steps();
        p.set_goal(s.round() as i32);
        while p.moving() {
            p.advance(0.001);
            assert!(p.velocity_steps_per_s() >= -1e-6);
        }
        assert_eq!(p.position_steps(), s.round());
    }
}
