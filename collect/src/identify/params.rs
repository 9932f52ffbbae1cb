//! The identified parameters as one vector, and how a vector turns a base description into a
//! candidate robot.
//!
//! Layout (`theta`): the camera first (position x, y, z in m; the view axis' yaw and pitch in
//! rad; the vertical field of view in rad), then four per anchor in actuator order (the pad's
//! offset along y and z in m; the pull direction's tilt in rad about two axes across it), then
//! four global log-scales: the silicone's stiffness (written into `silicone.young_pa`, thickness
//! held: see the module docs of `identify`), the jaw servo's stiffness (`sim.jaw_kp`), the soft
//! tissue's foundation stiffness (`tissue.young_pa`, its thickness held: the foundation's spring
//! per vertex goes as `E/t`, so the landmarks can only see that ratio) and the couplers' stiffness
//! (`sim.coupler_n_per_m`; a description without couplers has rigid pads, and the scale does
//! nothing). The base description is `theta = camera of the base, 0 elsewhere`.

use facetwin_mjcf::Description;
use facetwin_mjcf::description::CameraSpec;
use facetwin_mjcf::vec3::{cross, dot, norm, normalise_floored, sub};

use crate::error::{CollectError, Result};

pub const CAMERA_PARAMS: usize = 6;
pub const PER_ANCHOR: usize = 4;
pub const GLOBAL_PARAMS: usize = 4;

/// The camera as the fit sees it: position, view-axis angles and field of view; the distance to
/// the target (which does not change the image) is kept from the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    pub pos_m: [f64; 3],
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub fovy_rad: f64,
}

impl CameraPose {
    pub fn of(spec: &CameraSpec) -> Self {
        let f = normalise(sub(spec.target_m, spec.pos_m));
        CameraPose {
            pos_m: spec.pos_m,
            yaw_rad: f[1].atan2(f[0]),
            pitch_rad: f[2].clamp(-1.0, 1.0).asin(),
            fovy_rad: spec.fovy_deg.to_radians(),
        }
    }

    pub fn forward(&self) -> [f64; 3] {
        let (cp, sp) = (self.pitch_rad.cos(), self.pitch_rad.sin());
        [cp * self.yaw_rad.cos(), cp * self.yaw_rad.sin(), sp]
    }

    /// Writes the pose into a camera spec, keeping its target distance.
    pub fn write(&self, spec: &mut CameraSpec) {
        let dist = norm(sub(spec.target_m, spec.pos_m)).max(1e-3);
        let f = self.forward();
        spec.pos_m = self.pos_m;
        spec.target_m = [0, 1, 2].map(|i| self.pos_m[i] + dist * f[i]);
        spec.fovy_deg = self.fovy_rad.to_degrees();
    }

    /// Projects a world point into a `w × h` image, as the MJCF's camera does (`xyaxes` from the
    /// view axis and world up, `fovy` vertical, square pixels, centre at the image centre).
    pub fn project(&self, p: [f64; 3], w: f64, h: f64) -> [f64; 2] {
        let fwd = self.forward();
        let right = normalise(cross(fwd, [0.0, 0.0, 1.0]));
        let up = cross(right, fwd);
        let d = sub(p, self.pos_m);
        let depth = dot(d, fwd).max(1e-6);
        let focal = h / 2.0 / (self.fovy_rad / 2.0).tan();
        [
            w / 2.0 + focal * dot(d, right) / depth,
            h / 2.0 - focal * dot(d, up) / depth,
        ]
    }

    fn to_slice(self) -> [f64; CAMERA_PARAMS] {
        [
            self.pos_m[0],
            self.pos_m[1],
            self.pos_m[2],
            self.yaw_rad,
            self.pitch_rad,
            self.fovy_rad,
        ]
    }

    pub fn from_slice(t: &[f64]) -> Self {
        CameraPose {
            pos_m: [t[0], t[1], t[2]],
            yaw_rad: t[3],
            pitch_rad: t[4],
            fovy_rad: t[5],
        }
    }
}

/// The parameter space over a base description.
#[derive(Clone, Debug)]
pub struct Space {
    pub base: Description,
    /// Names of the 22 linkage anchors, in `theta` order.
    pub anchors: Vec<String>,
    /// Which parameters are fitted (the others stay at the base).
    pub active: Vec<bool>,
}

impl Space {
    pub fn new(base: &Description) -> Self {
        let base = base.with_explicit_anchors();
        let anchors: Vec<String> = base.anchors.iter().map(|a| a.actuator.clone()).collect();
        let n = CAMERA_PARAMS + PER_ANCHOR * anchors.len() + GLOBAL_PARAMS;
        Space {
            base,
            anchors,
            active: vec![true; n],
        }
    }

    /// Fits only the named groups: `camera`, `silicone`, `jaw`, `tissue`, `couplers`, `anchors` (all 22) or an anchor's
    /// actuator name (e.g. `cheek_raise_l`). Unknown names are an error that lists the known ones.
    pub fn only(mut self, groups: &[String]) -> Result<Self> {
        if groups.is_empty() {
            return Ok(self);
        }
        self.active.iter_mut().for_each(|a| *a = false);
        let g = self.global_start();
        for name in groups {
            let range = match name.as_str() {
                "camera" => 0..CAMERA_PARAMS,
                "silicone" => g..g + 1,
                "jaw" => g + 1..g + 2,
                "tissue" => g + 2..g + 3,
                "couplers" => g + 3..g + 4,
                "anchors" => CAMERA_PARAMS..g,
                a => match self.anchors.iter().position(|x| x == a) {
                    Some(k) => CAMERA_PARAMS + PER_ANCHOR * k..CAMERA_PARAMS + PER_ANCHOR * (k + 1),
                    None => {
                        return Err(CollectError::UnknownParameterGroup {
                            group: a.to_string(),
                            anchors: self.anchors.join(", "),
                        });
                    }
                },
            };
            self.active[range].iter_mut().for_each(|a| *a = true);
        }
        Ok(self)
    }

    pub fn camera_active(&self) -> bool {
        self.active[..CAMERA_PARAMS].iter().any(|&a| a)
    }

    /// Number of parameters (active or not).
    pub fn len(&self) -> usize {
        CAMERA_PARAMS + PER_ANCHOR * self.anchors.len() + GLOBAL_PARAMS
    }

    /// Never true: the camera's parameters are always there.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The base description's vector.
    pub fn initial(&self) -> Vec<f64> {
        let mut t = vec![0.0; self.len()];
        t[..CAMERA_PARAMS].copy_from_slice(&CameraPose::of(&self.base.camera).to_slice());
        t
    }

    /// Index of the silicone-stiffness log-scale (the jaw's, the tissue's and the couplers' follow).
    pub fn global_start(&self) -> usize {
        CAMERA_PARAMS + PER_ANCHOR * self.anchors.len()
    }

    /// Name and unit of every parameter, for reports.
    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = [
            "camera.x_m",
            "camera.y_m",
            "camera.z_m",
            "camera.yaw_rad",
            "camera.pitch_rad",
            "camera.fovy_rad",
        ]
        .map(String::from)
        .to_vec();
        for a in &self.anchors {
            for p in ["dy_m", "dz_m", "tilt1_rad", "tilt2_rad"] {
                n.push(format!("{a}.{p}"));
            }
        }
        n.push("silicone.log_membrane_scale".into());
        n.push("sim.log_jaw_kp_scale".into());
        n.push("tissue.log_foundation_scale".into());
        n.push("sim.log_coupler_scale".into());
        n
    }

    /// Forward-difference step of each physical parameter, and every parameter's prior standard
    /// deviation (the fit's weak pull toward the base: one standard deviation costs as much as
    /// 1 px on one landmark coordinate).
    pub fn step_and_sigma(&self, i: usize) -> (f64, f64) {
        if i < CAMERA_PARAMS {
            // No finite-difference step (the camera's columns are analytic reprojections); the
            // prior only settles the near-flat valley of distance against field of view.
            return (0.0, if i < 3 { 0.01 } else { 0.05 });
        }
        if i >= self.global_start() {
            return (0.1, 3.0);
        }
        match (i - CAMERA_PARAMS) % PER_ANCHOR {
            0 | 1 => (5e-4, 9e-3),
            _ => (0.05, 0.9),
        }
    }

    /// The most one trial step may change parameter `i` (`None`: unbounded), in its own unit.
    ///
    /// A trust region in physical units. The Jacobian is measured by forward differences of
    /// 0.5 mm, 0.05 rad and 0.1 (see [`Space::step_and_sigma`]); a Gauss-Newton step along a
    /// direction the landmarks barely see can ask for a pad to travel centimetres, far outside
    /// where that linearisation holds and across the mesh nodes that the rig puts the pads on (a
    /// pad sits on a node within half a cell, about 4 mm), so two pads land on one vertex and
    /// the model is refused. A trial is therefore scaled down as a whole (its direction kept)
    /// until no pad moves more than 2 mm, no pull turns more than 0.1 rad (5.7°) and no stiffness
    /// changes by more than a factor e^0.5 (1.65); each rejected trial of an iteration halves the
    /// region (`identify`'s trials), so a step that fails at 2 mm is tried at 1 mm. The camera is
    /// not bounded: it is refitted by reprojection after every trial.
    pub fn step_bound(&self, i: usize) -> Option<f64> {
        if i < CAMERA_PARAMS {
            return None;
        }
        if i >= self.global_start() {
            return Some(0.5);
        }
        match (i - CAMERA_PARAMS) % PER_ANCHOR {
            0 | 1 => Some(2e-3),
            _ => Some(0.1),
        }
    }

    /// `step` (one entry per parameter in `columns`) scaled down as a whole so that no entry
    /// exceeds `radius` (a fraction, 1 = the full region) times its [`Space::step_bound`], and
    /// the factor it was scaled by (1 when within bounds).
    pub fn bounded_step(&self, columns: &[usize], step: &[f64], radius: f64) -> (Vec<f64>, f64) {
        let scale = columns
            .iter()
            .zip(step)
            .filter_map(|(&i, d)| {
                self.step_bound(i)
                    .map(|b| radius * b / d.abs().max(f64::MIN_POSITIVE))
            })
            .fold(1.0f64, f64::min);
        (step.iter().map(|d| d * scale).collect(), scale)
    }

    /// The camera part of `theta`.
    pub fn camera(&self, theta: &[f64]) -> CameraPose {
        CameraPose::from_slice(&theta[..CAMERA_PARAMS])
    }

    /// The description `theta` stands for.
    pub fn apply(&self, theta: &[f64]) -> Description {
        let mut d = self.base.clone();
        self.camera(theta).write(&mut d.camera);
        for (k, a) in d.anchors.iter_mut().enumerate() {
            let t = &theta[CAMERA_PARAMS + PER_ANCHOR * k..CAMERA_PARAMS + PER_ANCHOR * (k + 1)];
            a.uv_m[0] += t[0];
            a.uv_m[1] += t[1];
            a.pull = tilt(a.pull, t[2], t[3]);
            // A right-side pad stays on the right (the description's rule), a left one on the left.
            if a.actuator.ends_with("_r") {
                a.uv_m[0] = a.uv_m[0].min(0.0);
            } else if a.actuator.ends_with("_l") {
                a.uv_m[0] = a.uv_m[0].max(0.0);
            }
        }
        let g = self.global_start();
        d.silicone.young_pa *= theta[g].exp();
        d.sim.jaw_kp *= theta[g + 1].exp();
        d.tissue.young_pa *= theta[g + 2].exp();
        if let Some(k) = d.sim.coupler_n_per_m.as_mut() {
            *k *= theta[g + 3].exp();
        }
        d
    }
}

/// `pull` (normalised) tilted by `t1` and `t2` (rad, small-angle) about two axes across it.
pub fn tilt(pull: [f64; 3], t1: f64, t2: f64) -> [f64; 3] {
    let p = normalise(pull);
    let helper = if p[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let e1 = normalise(cross(p, helper));
    let e2 = cross(p, e1);
    normalise([0, 1, 2].map(|i| p[i] + t1.tan() * e1[i] + t2.tan() * e2[i]))
}

/// Angle between two directions (rad).
pub fn angle_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    dot(normalise(a), normalise(b)).clamp(-1.0, 1.0).acos()
}

/// `a / max(|a|, 1e-12)`: identify's directions stay finite for a zero vector.
fn normalise(a: [f64; 3]) -> [f64; 3] {
    normalise_floored(a, 1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_step_is_scaled_as_a_whole_into_the_trust_region_and_a_short_one_is_kept() {
        let space = Space::new(&Description::embedded());
        let pad_dy = CAMERA_PARAMS; // the first anchor's offset along y
        let tilt1 = CAMERA_PARAMS + 2;
        let silicone = space.global_start();
        let columns = [0, pad_dy, tilt1, silicone];
        // A Gauss-Newton step along a weakly seen direction: the pad 40 mm, the rest small.
        let long = [0.3, 0.040, 0.02, 0.1];
        let (bounded, scale) = space.bounded_step(&columns, &long, 1.0);
        assert!((bounded[1] - 0.002).abs() < 1e-15, "{bounded:?}");
        assert!((scale - 0.05).abs() < 1e-12);
        for (b, l) in bounded.iter().zip(&long) {
            assert!((b / l - scale).abs() < 1e-12, "direction kept");
        }
        // Half the region after a rejection: the pad moves 1 mm.
        let (half, _) = space.bounded_step(&columns, &long, 0.5);
        assert!((half[1] - 0.001).abs() < 1e-15, "{half:?}");
        // A step inside the region is not touched; the camera alone is never bounded.
        let short = [0.3, 0.001, 0.02, 0.1];
        assert_eq!(
            space.bounded_step(&columns, &short, 1.0),
            (short.to_vec(), 1.0)
        );
        assert_eq!(space.bounded_step(&[0], &[5.0], 0.25), (vec![5.0], 1.0));
        // A pull turns at most 0.1 rad, a stiffness by e^0.5.
        let (b, _) = space.bounded_step(&[tilt1, silicone], &[1.0, 0.2], 1.0);
        assert!(
            (b[0] - 0.1).abs() < 1e-15 && (b[1] - 0.02).abs() < 1e-15,
            "{b:?}"
        );
        let (b, _) = space.bounded_step(&[silicone], &[-2.0], 1.0);
        assert!((b[0] + 0.5).abs() < 1e-15, "{b:?}");
    }
}
