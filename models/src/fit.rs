//! Landmark fitting: 2D landmarks (and optionally 3D) → `(e, p, m)` and a scale-and-translation
//! camera, by regularised least squares with Levenberg-Marquardt.
//!
//! Camera: weak perspective looking at the face along the head's -x axis, as the twin's camera
//! does: `u = s·y + t_u`, `v = -s·z + t_v` (pixels; `s` in px/m) for a posed landmark `(x, y, z)`.
//! Unknowns: shape (S), expression (E), global rotation (3), jaw (3), eye yaw and pitch (2, shared
//! by both eyes), `s`, `t_u`, `t_v`. Priors: `λ_m‖m‖² + λ_e‖e‖² + λ_p‖jaw, eyes‖²` (the bases
//! are scaled so one unit is one standard deviation of a shape component or a full AU), which
//! keep the problem identifiable where the landmarks are not (e.g. shape along the view axis).
//! AU intensities are bounded to FACS's `[0, 1]` by default (`FitOptions::expression_bounds`,
//! projected Levenberg-Marquardt): unbounded, a face the head model cannot make exactly (the
//! twin's) is explained by AUs pulling backwards or at several times a full human movement.
//!
//! Jacobian: analytic for shape and expression (landmarks are linear in them through the skinning
//! of the current pose), numeric (central differences) for the 8 pose angles. Only the 70
//! landmark points are evaluated, never the whole mesh.
//!
//! The iterations are the shared solver's (`facetwin_lsq::minimise`, the rules in
//! `lsq_options`); this module gives it the residuals, the normal equations of the Jacobian
//! (`facetwin_lsq::normal::Dense`, with the AUs held at a bound) and the projection onto the
//! bounds. [`FitResult::log`] is its log, one entry per iteration.

use facetwin_lsq::normal::Dense;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{ModelsError, Result};
use crate::head::{
    HeadModel, HeadParams, JOINT_EYE_LEFT, JOINT_EYE_RIGHT, JOINT_GLOBAL, JOINT_JAW,
    LandmarkEmbedding, Pose,
};

/// Fitting options.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FitOptions {
    pub lambda_shape: f64,
    pub lambda_expression: f64,
    pub lambda_pose: f64,
    /// Weight of a 3D residual in px per metre (when 3D targets are given).
    pub weight_3d_px_per_m: f64,
    pub max_iterations: usize,
    /// Stop when the relative cost decrease falls below this.
    pub tolerance: f64,
    /// Hold the shape at these values (e.g. the robot's own morphology `m_robot`) and fit only
    /// expression, pose and camera.
    pub fixed_shape: Option<Vec<f64>>,
    /// Bounds on every AU intensity, `[lower, upper]` (`None`: unbounded). FACS intensities run
    /// from absent (0) to maximal (1, the head model's calibrated full movement): a fit outside
    /// them explains a face by muscles pulling backwards or several times harder than a human
    /// can, which is how an unbounded fit reads a face that is not a head-model face (the twin's
    /// open mouth read as AU15 at 3.3 and AU20 at -2.8).
    #[serde(default = "default_expression_bounds")]
    pub expression_bounds: Option<[f64; 2]>,
}

/// FACS intensities: absent (0) to maximal (1).
pub fn default_expression_bounds() -> Option<[f64; 2]> {
    Some([0.0, 1.0])
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            lambda_shape: 1e-4,
            lambda_expression: 1e-4,
            lambda_pose: 1e-4,
            weight_3d_px_per_m: 1000.0,
            max_iterations: 60,
            tolerance: 1e-12,
            fixed_shape: None,
            expression_bounds: default_expression_bounds(),
        }
    }
}

/// What the fit found.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FitResult {
    pub params: HeadParams,
    pub scale_px_per_m: f64,
    pub translation_px: [f64; 2],
    /// RMS 2D reprojection error over the visible landmarks (px).
    pub rms_px: f64,
    pub iterations: usize,
    /// The solver's log, one entry per iteration (cost, damping, accepted, step norm).
    #[serde(default)]
    pub log: Vec<facetwin_lsq::Iteration>,
}

/// Per landmark: its three corners (vertex, barycentric weight) or a joint point.
enum Src {
    Mesh([(usize, f64); 3]),
    Joint(usize, Vector3<f64>),
    Missing,
}

/// A reusable fitter for one head model (precomputes the landmark rows of the bases).
pub struct Fitter<'a> {
    model: &'a HeadModel,
    srcs: Vec<Src>,
    rest: Vec<Vector3<f64>>,
    /// Rows of `[shape_dirs | expr_dirs]` of each mesh corner of each landmark, row-major and
    /// contiguous (`3 × (S+E)` per vertex), keyed by vertex: the bases' columns are 7k long and
    /// strided access to them dominated the fit before this copy.
    corner_rows: std::collections::BTreeMap<usize, Vec<f64>>,
}

const POSE_PARAMS: usize = 8;

impl<'a> Fitter<'a> {
    pub fn new(model: &'a HeadModel) -> Self {
        let srcs: Vec<Src> = model
            .landmarks
            .iter()
            .map(|l| match l {
                LandmarkEmbedding::Mesh { face, weights } => {
                    let f = model.faces[*face];
                    Src::Mesh([0, 1, 2].map(|c| (f[c] as usize, weights[c])))
                }
                LandmarkEmbedding::Joint { joint, offset_m } => {
                    Src::Joint(*joint, Vector3::from(*offset_m))
                }
                LandmarkEmbedding::Missing => Src::Missing,
            })
            .collect();
        let rest = model.joint_rest(&model.shaped(&model.zero_params()));
        let (sc, ec) = (model.shape_count(), model.expr_count());
        let mut corner_rows = std::collections::BTreeMap::new();
        for src in &srcs {
            if let Src::Mesh(corners) = src {
                for &(vi, _) in corners {
                    corner_rows.entry(vi).or_insert_with(|| {
                        let mut rows = Vec::with_capacity(3 * (sc + ec));
                        for k in 0..3 {
                            rows.extend((0..sc).map(|j| model.shape_dirs[(3 * vi + k, j)]));
                            rows.extend((0..ec).map(|j| model.expr_dirs[(3 * vi + k, j)]));
                        }
                        rows
                    });
                }
            }
        }
        Self {
            model,
            srcs,
            rest,
            corner_rows,
        }
    }

    fn dims(&self) -> (usize, usize) {
        (self.model.shape_count(), self.model.expr_count())
    }

    fn pose_of(theta: &[f64], s: usize, e: usize) -> Pose {
        let o = s + e;
        let mut p = Pose::default();
        p.joints_aa_rad[JOINT_GLOBAL] = [theta[o], theta[o + 1], theta[o + 2]];
        p.joints_aa_rad[JOINT_JAW] = [theta[o + 3], theta[o + 4], theta[o + 5]];
        // Eyes: yaw about z, pitch about y (head frame), the same for both.
        p.joints_aa_rad[JOINT_EYE_LEFT] = [0.0, theta[o + 7], theta[o + 6]];
        p.joints_aa_rad[JOINT_EYE_RIGHT] = [0.0, theta[o + 7], theta[o + 6]];
        p
    }

    /// Posed landmarks for `theta`, plus (when `want_linear`) `d landmark / d [m, e]` (3 × (S+E)) each.
    fn landmarks(
        &self,
        theta: &[f64],
        want_linear: bool,
    ) -> (Vec<Option<Vector3<f64>>>, Vec<DMatrix<f64>>) {
        let m = self.model;
        let (s, e) = self.dims();
        let pose = Self::pose_of(theta, s, e);
        let t = m.joint_transforms(&pose, &self.rest);
        let ms = &theta[..s];
        let es = &theta[s..s + e];
        let mut out = Vec::with_capacity(self.srcs.len());
        let mut jac = Vec::new();
        for src in &self.srcs {
            match src {
                Src::Mesh(corners) => {
                    let mut p = Vector3::zeros();
                    let mut d = if want_linear {
                        DMatrix::zeros(3, s + e)
                    } else {
                        DMatrix::zeros(0, 0)
                    };
                    for &(vi, bw) in corners {
                        let Some(rows) = self.corner_rows.get(&vi) else {
                            continue;
                        };
                        let w = s + e;
                        let mut shaped = Vector3::from(m.template_m[vi]);
                        for k in 0..3 {
                            let row = &rows[k * w..(k + 1) * w];
                            shaped[k] += row[..s].iter().zip(ms).map(|(a, b)| a * b).sum::<f64>()
                                + row[s..].iter().zip(es).map(|(a, b)| a * b).sum::<f64>();
                        }
                        p += bw * m.skin_point(&t, vi, shaped);
                        if want_linear {
                            let mut a = Matrix3::zeros();
                            for k in 0..m.joint_count() {
                                let wk = m.weights[(vi, k)];
                                if wk != 0.0 {
                                    a += wk * t.rotation[k];
                                }
                            }
                            for j in 0..w {
                                let col = Vector3::new(rows[j], rows[w + j], rows[2 * w + j]);
                                let dc = bw * (a * col);
                                for k in 0..3 {
                                    d[(k, j)] += dc[k];
                                }
                            }
                        }
                    }
                    out.push(Some(p));
                    jac.push(d);
                }
                Src::Joint(j, off) => {
                    out.push(Some(t.rotation[*j] * off + t.translation[*j]));
                    jac.push(DMatrix::zeros(3, if want_linear { s + e } else { 0 }));
                }
                Src::Missing => {
                    out.push(None);
                    jac.push(DMatrix::zeros(3, if want_linear { s + e } else { 0 }));
                }
            }
        }
        (out, jac)
    }

    /// Fits to 2D landmarks (`visible[i]` false = ignored), optionally also to 3D ones (head frame, m).
    pub fn fit(
        &self,
        landmarks_px: &[[f64; 2]],
        visible: &[bool],
        landmarks_3d_m: Option<&[[f64; 3]]>,
        opts: &FitOptions,
    ) -> Result<FitResult> {
        let n = self.srcs.len();
        if landmarks_px.len() != n || visible.len() != n {
            return Err(ModelsError::Fit(format!(
                "expected {n} landmarks and visibility flags, got {} and {}",
                landmarks_px.len(),
                visible.len()
            )));
        }
        if let Some(l3) = landmarks_3d_m
            && l3.len() != n
        {
            return Err(ModelsError::Fit(format!(
                "expected {n} 3D landmarks, got {}",
                l3.len()
            )));
        }
        let used: Vec<bool> = (0..n)
            .map(|i| {
                visible[i]
                    && !matches!(self.srcs[i], Src::Missing)
                    && landmarks_px[i].iter().all(|x| x.is_finite())
            })
            .collect();
        let count = used.iter().filter(|u| **u).count();
        if count < 6 {
            return Err(ModelsError::Fit(format!(
                "only {count} usable landmarks; need at least 6"
            )));
        }
        let (s, e) = self.dims();
        let np = s + e + POSE_PARAMS + 3;
        let mut theta = vec![0.0; np];
        if let Some(fs) = &opts.fixed_shape {
            if fs.len() != s {
                return Err(ModelsError::Fit(format!(
                    "fixed shape: expected {s} values, got {}",
                    fs.len()
                )));
            }
            theta[..s].copy_from_slice(fs);
        }
        // Initial camera: least squares of the neutral face's landmarks onto the targets.
        let (l0, _) = self.landmarks(&theta, false);
        let (mut sy, mut sz, mut su, mut sv, mut syy, mut szz, mut syu, mut szv) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for i in (0..n).filter(|&i| used[i]) {
            if let Some(p) = l0[i] {
                let (y, z, u, v) = (p.y, -p.z, landmarks_px[i][0], landmarks_px[i][1]);
                sy += y;
                sz += z;
                su += u;
                sv += v;
                syy += y * y;
                szz += z * z;
                syu += y * u;
                szv += z * v;
            }
        }
        let c = count as f64;
        let var = (syy - sy * sy / c) + (szz - sz * sz / c);
        let cov = (syu - sy * su / c) + (szv - sz * sv / c);
        let scale0 = if var > 0.0 { cov / var } else { 1.0 };
        theta[np - 3] = scale0;
        theta[np - 2] = (su - scale0 * sy) / c;
        theta[np - 1] = (sv - scale0 * sz) / c;

        let mut problem = FitProblem {
            fitter: self,
            landmarks_px,
            used: &used,
            landmarks_3d_m,
            opts,
            theta,
            r: DVector::zeros(0),
            normal: None,
            candidate: None,
        };
        let (r, cost) = problem.cost_of(&problem.theta);
        problem.r = r;
        let log = facetwin_lsq::minimise(&mut problem, cost, &lsq_options(opts));
        Ok(self.result(problem.theta, landmarks_px, &used, log))
    }

    fn result(
        &self,
        theta: Vec<f64>,
        landmarks_px: &[[f64; 2]],
        used: &[bool],
        log: Vec<facetwin_lsq::Iteration>,
    ) -> FitResult {
        let (s, e) = self.dims();
        let np = theta.len();
        let (pts, _) = self.landmarks(&theta, false);
        let (mut se, mut k) = (0.0, 0usize);
        for i in 0..pts.len() {
            if let (true, Some(p)) = (used[i], pts[i]) {
                let [u, v] = project(p.into(), theta[np - 3], [theta[np - 2], theta[np - 1]]);
                se += (u - landmarks_px[i][0]).powi(2) + (v - landmarks_px[i][1]).powi(2);
                k += 1;
            }
        }
        FitResult {
            params: HeadParams {
                shape: theta[..s].to_vec(),
                expression: theta[s..s + e].to_vec(),
                pose: Self::pose_of(&theta, s, e),
            },
            scale_px_per_m: theta[np - 3],
            translation_px: [theta[np - 2], theta[np - 1]],
            rms_px: (se / k.max(1) as f64).sqrt(),
            iterations: log.len(),
            log,
        }
    }

    fn residuals(
        &self,
        theta: &[f64],
        px: &[[f64; 2]],
        used: &[bool],
        l3: Option<&[[f64; 3]]>,
        opts: &FitOptions,
    ) -> DVector<f64> {
        let (s, e) = self.dims();
        let np = theta.len();
        let (pts, _) = self.landmarks(theta, false);
        let mut r = Vec::new();
        for i in 0..pts.len() {
            if let (true, Some(p)) = (used[i], pts[i]) {
                let [u, v] = project(p.into(), theta[np - 3], [theta[np - 2], theta[np - 1]]);
                r.push(u - px[i][0]);
                r.push(v - px[i][1]);
                if let Some(l3) = l3 {
                    for k in 0..3 {
                        r.push(opts.weight_3d_px_per_m * (p[k] - l3[i][k]));
                    }
                }
            }
        }
        let (lm, le, lp) = (
            opts.lambda_shape.sqrt(),
            opts.lambda_expression.sqrt(),
            opts.lambda_pose.sqrt(),
        );
        let lm = if opts.fixed_shape.is_some() { 0.0 } else { lm };
        r.extend(theta[..s].iter().map(|x| lm * x));
        r.extend(theta[s..s + e].iter().map(|x| le * x));
        r.extend(theta[s + e + 3..s + e + POSE_PARAMS].iter().map(|x| lp * x));
        DVector::from_vec(r)
    }

    fn jacobian(
        &self,
        theta: &[f64],
        _px: &[[f64; 2]],
        used: &[bool],
        l3: Option<&[[f64; 3]]>,
        opts: &FitOptions,
    ) -> DMatrix<f64> {
        let (s, e) = self.dims();
        let np = theta.len();
        let (pts, lin) = self.landmarks(theta, true);
        let per = if l3.is_some() { 5 } else { 2 };
        let rows_lm = used
            .iter()
            .zip(&pts)
            .filter(|(u, p)| **u && p.is_some())
            .count()
            * per;
        let rows = rows_lm + s + e + (POSE_PARAMS - 3);
        let mut j = DMatrix::zeros(rows, np);
        let sc = theta[np - 3];
        // Numeric pose columns: landmark positions at theta ± h.
        let h = 1e-6;
        let mut dpose: Vec<Vec<Option<Vector3<f64>>>> = Vec::with_capacity(POSE_PARAMS);
        for q in 0..POSE_PARAMS {
            let mut tp = theta.to_vec();
            let mut tm = theta.to_vec();
            tp[s + e + q] += h;
            tm[s + e + q] -= h;
            let (pp, _) = self.landmarks(&tp, false);
            let (pm, _) = self.landmarks(&tm, false);
            dpose.push(
                pp.iter()
                    .zip(&pm)
                    .map(|(a, b)| match (a, b) {
                        (Some(a), Some(b)) => Some((a - b) / (2.0 * h)),
                        _ => None,
                    })
                    .collect(),
            );
        }
        let mut row = 0;
        for i in 0..pts.len() {
            let (true, Some(p)) = (used[i], pts[i]) else {
                continue;
            };
            for c in 0..s + e {
                j[(row, c)] = sc * lin[i][(1, c)];
                j[(row + 1, c)] = -sc * lin[i][(2, c)];
                if l3.is_some() {
                    for k in 0..3 {
                        j[(row + 2 + k, c)] = opts.weight_3d_px_per_m * lin[i][(k, c)];
                    }
                }
            }
            for (q, dq) in dpose.iter().enumerate() {
                if let Some(d) = dq[i] {
                    j[(row, s + e + q)] = sc * d.y;
                    j[(row + 1, s + e + q)] = -sc * d.z;
                    if l3.is_some() {
                        for k in 0..3 {
                            j[(row + 2 + k, s + e + q)] = opts.weight_3d_px_per_m * d[k];
                        }
                    }
                }
            }
            j[(row, np - 3)] = p.y;
            j[(row + 1, np - 3)] = -p.z;
            j[(row, np - 2)] = 1.0;
            j[(row + 1, np - 1)] = 1.0;
            row += per;
        }
        let (lm, le, lp) = (
            opts.lambda_shape.sqrt(),
            opts.lambda_expression.sqrt(),
            opts.lambda_pose.sqrt(),
        );
        if opts.fixed_shape.is_some() {
            // Held: no column, no prior (the step leaves them where they are).
            for r in 0..rows_lm {
                for c in 0..s {
                    j[(r, c)] = 0.0;
                }
            }
        } else {
            for c in 0..s {
                j[(row + c, c)] = lm;
            }
        }
        for c in 0..e {
            j[(row + s + c, s + c)] = le;
        }
        for q in 0..POSE_PARAMS - 3 {
            j[(row + s + e + q, s + e + 3 + q)] = lp;
        }
        j
    }
}

/// The fit's rules for the shared solver: damping from `1e-3`, ×10 on a rejected or unsolvable
/// step, ×0.3 (floor `1e-12`) on an accepted one, 10 trials an iteration, done when the relative
/// decrease falls below [`FitOptions::tolerance`].
fn lsq_options(opts: &FitOptions) -> facetwin_lsq::Options {
    facetwin_lsq::Options {
        initial_lambda: 1e-3,
        accept: facetwin_lsq::Shrink::Times(0.3),
        lambda_floor: 1e-12,
        reject_factor: 10.0,
        singular_factor: 10.0,
        trials: 10,
        stop: facetwin_lsq::Stop::RelativeDecrease {
            tolerance: opts.tolerance,
            floor: 1e-300,
        },
        max_iterations: opts.max_iterations,
    }
}

/// One landmark fit as the shared solver sees it: the current parameters and residuals, the
/// normal equations of the last linearisation, the last candidate.
struct FitProblem<'f, 'm> {
    fitter: &'f Fitter<'m>,
    landmarks_px: &'f [[f64; 2]],
    used: &'f [bool],
    landmarks_3d_m: Option<&'f [[f64; 3]]>,
    opts: &'f FitOptions,
    theta: Vec<f64>,
    r: DVector<f64>,
    normal: Option<Dense>,
    candidate: Option<(Vec<f64>, DVector<f64>)>,
}

impl FitProblem<'_, '_> {
    /// The residuals at `theta` and their sum of squares.
    fn cost_of(&self, theta: &[f64]) -> (DVector<f64>, f64) {
        let r = self.fitter.residuals(
            theta,
            self.landmarks_px,
            self.used,
            self.landmarks_3d_m,
            self.opts,
        );
        let c = r.dot(&r);
        (r, c)
    }
}

impl facetwin_lsq::Problem for FitProblem<'_, '_> {
    fn linearise(&mut self) {
        let (s, e) = self.fitter.dims();
        let j = self.fitter.jacobian(
            &self.theta,
            self.landmarks_px,
            self.used,
            self.landmarks_3d_m,
            self.opts,
        );
        let mut normal = Dense::new(&j, &self.r);
        let g = normal.gradient();
        // Bounded AUs (projected Levenberg-Marquardt): an AU at a bound whose gradient
        // points outwards is held this iteration; every step is projected onto the box.
        let held: Vec<bool> = (0..self.theta.len())
            .map(|d| match self.opts.expression_bounds {
                Some([lo, hi]) if (s..s + e).contains(&d) => {
                    (self.theta[d] <= lo && g[d] > 0.0) || (self.theta[d] >= hi && g[d] < 0.0)
                }
                _ => false,
            })
            .collect();
        normal.hold(held);
        self.normal = Some(normal);
    }
}

impl facetwin_lsq::Trials for FitProblem<'_, '_> {
    fn step(&mut self, lambda: f64) -> Option<Vec<f64>> {
        self.normal.as_ref()?.step(lambda)
    }

    fn trial(&mut self, step: &[f64]) -> Option<f64> {
        let (s, e) = self.fitter.dims();
        let mut cand: Vec<f64> = self.theta.iter().zip(step).map(|(t, d)| t + d).collect();
        if let Some([lo, hi]) = self.opts.expression_bounds {
            for x in &mut cand[s..s + e] {
                *x = x.clamp(lo, hi);
            }
        }
        let (rc, cc) = self.cost_of(&cand);
        self.candidate = Some((cand, rc));
        Some(cc)
    }

    fn accept(&mut self) {
        if let Some((theta, r)) = self.candidate.take() {
            self.theta = theta;
            self.r = r;
        }
    }
}

/// Projects landmarks with the fit's camera model (for rendering a fit over an image, or tests).
pub fn project(p: [f64; 3], scale_px_per_m: f64, translation_px: [f64; 2]) -> [f64; 2] {
    [
        scale_px_per_m * p[1] + translation_px[0],
        -scale_px_per_m * p[2] + translation_px[1],
    ]
}
