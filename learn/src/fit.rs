//! `facetwin fit DATASET`: the landmark fit of the embedded head model on every sample of a twin
//! dataset: the fast way to get `(e, p, m)` from the twin's exact landmarks (the baseline the
//! EDM is compared with, and the `--target fit` of ETM training).
//!
//! The robot's morphology is fixed: the twin's settled neutral face is fitted first (shape free),
//! giving `m_robot` and the expression of the robot's rest pose `e_neutral` (silicone sagging
//! under gravity reads as a little negative AU6/AU10); every sample is then fitted with the shape
//! held at `m_robot`, and its expression is reported relative to the neutral one
//! (`expression = e - e_neutral`, so the neutral face reads as zero), the raw fit beside it.
//!
//! Output: one JSON object per line, in index order: `index`, `status`, `rms_px`, `iterations`,
//! `expression` (AU name → value, relative), `expression_raw`, `jaw_rad`, `global_aa_rad`; the
//! first line is the neutral calibration (`"neutral": true`, with `shape` = `m_robot`).

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::error::{Context, Result};
use facetwin_models::head::{HeadModel, JOINT_GLOBAL, JOINT_JAW};
use facetwin_models::{FitOptions, FitResult, Fitter, embedded};
use facetwin_recordings::{Dataset, SampleStatus, StatusFilter};

/// Prior weights of the fit of twin samples (px² per unit²: one unit is one standard deviation of
/// shape, one full AU).
pub const LAMBDA_SHAPE: f64 = 0.1;
pub const LAMBDA_EXPRESSION: f64 = 1.0;

/// The fit with the robot's morphology held at its settled neutral face, and that face's own
/// expression to subtract (see the module docs).
pub struct NeutralFit<'a> {
    fitter: Fitter<'a>,
    opts: FitOptions,
    pub e_neutral: Vec<f64>,
    pub neutral: FitResult,
    use_3d: bool,
}

impl<'a> NeutralFit<'a> {
    /// Settles the twin's neutral face and fits it at `size` px (shape free).
    pub fn calibrate(
        model: &'a HeadModel,
        twin: &mut facetwin_sim::FaceSim,
        size: u32,
        use_3d: bool,
        lambda_shape: f64,
        lambda_expression: f64,
    ) -> Result<Self> {
        settle_neutral(twin)?;
        let lm = twin.landmarks(size, size);
        Self::from_landmarks(
            model,
            &lm.pixels,
            &lm.visible,
            use_3d.then_some(lm.world_m.as_slice()),
            lambda_shape,
            lambda_expression,
        )
    }

    /// Fits the robot's neutral face from its landmarks as they were read (shape free); the
    /// samples are then fitted in 3D too only when `world` is given.
    pub fn from_landmarks(
        model: &'a HeadModel,
        px: &[[f64; 2]],
        visible: &[bool],
        world: Option<&[[f64; 3]]>,
        lambda_shape: f64,
        lambda_expression: f64,
    ) -> Result<Self> {
        let fitter = Fitter::new(model);
        let mut opts = FitOptions {
            lambda_shape,
            lambda_expression,
            lambda_pose: 1e-2,
            ..FitOptions::default()
        };
        let neutral = fitter
            .fit(px, visible, world, &opts)
            .context("fitting the robot's neutral face")?;
        opts.fixed_shape = Some(neutral.params.shape.clone());
        Ok(Self {
            e_neutral: neutral.params.expression.clone(),
            fitter,
            opts,
            neutral,
            use_3d: world.is_some(),
        })
    }

    /// Fit of one face with the robot's shape held.
    pub fn fit(&self, px: &[[f64; 2]], visible: &[bool], world: &[[f64; 3]]) -> Result<FitResult> {
        Ok(self
            .fitter
            .fit(px, visible, self.use_3d.then_some(world), &self.opts)?)
    }

    /// AUs of a fit relative to the neutral face.
    pub fn relative(&self, r: &FitResult) -> Vec<f64> {
        r.params
            .expression
            .iter()
            .zip(&self.e_neutral)
            .map(|(a, b)| a - b)
            .collect()
    }

    /// The ETM representation of a fit: AUs relative to the neutral face, then the jaw angle.
    pub fn representation(&self, r: &FitResult) -> Vec<f64> {
        let mut e = self.relative(r);
        e.push(r.params.pose.joints_aa_rad[JOINT_JAW][1]);
        e
    }
}

/// Settles the twin at its neutral command from rest.
pub fn settle_neutral(twin: &mut facetwin_sim::FaceSim) -> Result<()> {
    twin.reset();
    let r = twin.settle(&facetwin_sim::SettleOptions {
        max_steps: 400,
        ..Default::default()
    })?;
    crate::error::ensure!(r.settled, "the twin's neutral face did not settle");
    Ok(())
}

/// One fitted sample: its index, facial command and fit.
pub struct FitRow {
    pub index: u64,
    pub command: Vec<f64>,
    pub fit: FitResult,
}

/// Fits every ok sample of a dataset (one pass over its metadata); also returns the fitting time (s).
fn fit_all(ds: &Dataset, nf: &NeutralFit) -> Result<(Vec<FitRow>, f64)> {
    let bar = indicatif::ProgressBar::new(ds.len());
    let mut rows = Vec::new();
    let mut secs = 0.0;
    for meta in ds.metadata(StatusFilter::Only(SampleStatus::Ok)) {
        let s = meta?.sample;
        let t = Instant::now();
        let fit = nf
            .fit(&s.landmarks_px, &s.landmarks_visible, &s.landmarks_world_m)
            .with_context(|| format!("sample {}", s.index))?;
        secs += t.elapsed().as_secs_f64();
        rows.push(FitRow {
            index: s.index,
            command: s.command[..facetwin_mjcf::FACIAL_COUNT].to_vec(),
            fit,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((rows, secs))
}

/// The dataset's image size (its first sample's camera).
pub fn image_size(ds: &Dataset) -> Result<u32> {
    Ok(facetwin_collect::observation::Observation::of_dataset(ds)?.size_px)
}

pub fn run(
    dir: &Path,
    out: &Path,
    use_3d: bool,
    lambda_shape: f64,
    lambda_expression: f64,
    twin: &mut facetwin_sim::FaceSim,
) -> Result<()> {
    let ds = Dataset::open(dir)?;
    let model = embedded();
    let nf = NeutralFit::calibrate(
        &model,
        twin,
        image_size(&ds)?,
        use_3d,
        lambda_shape,
        lambda_expression,
    )?;
    let (rows, secs) = fit_all(&ds, &nf)?;
    let tmp = out.with_extension("jsonl.tmp");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?,
    );
    let names = |e: &[f64]| -> serde_json::Map<String, serde_json::Value> {
        model
            .expr_names
            .iter()
            .zip(e)
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect()
    };
    writeln!(
        w,
        "{}",
        serde_json::json!({"neutral": true, "rms_px": nf.neutral.rms_px, "expression_raw": names(&nf.e_neutral), "shape": nf.neutral.params.shape})
    )?;
    for r in &rows {
        let line = serde_json::json!({
            "index": r.index,
            "status": SampleStatus::Ok.as_str(),
            "rms_px": r.fit.rms_px,
            "iterations": r.fit.iterations,
            "expression": names(&nf.relative(&r.fit)),
            "expression_raw": names(&r.fit.params.expression),
            "jaw_rad": r.fit.params.pose.joints_aa_rad[JOINT_JAW][1],
            "global_aa_rad": r.fit.params.pose.joints_aa_rad[JOINT_GLOBAL],
        });
        writeln!(w, "{line}").with_context(|| format!("cannot write {}", tmp.display()))?;
    }
    w.flush()?;
    drop(w);
    std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
    let n = rows.len().max(1) as f64;
    println!(
        "fitted {} ok samples of {} ({}): mean reprojection rms {:.3} px, {:.2} ms per fit; wrote {}",
        rows.len(),
        dir.display(),
        if use_3d {
            "2D + 3D landmarks"
        } else {
            "2D landmarks"
        },
        rows.iter().map(|r| r.fit.rms_px).sum::<f64>() / n,
        secs * 1e3 / n,
        out.display()
    );
    Ok(())
}

/// ETM training pairs from a twin dataset by the landmark fit: the robot's morphology `m_robot`
/// and, per ok sample, its facial command `a` (23) and expression `e` (20 AUs relative to the
/// robot's neutral face, then the jaw angle: 21).
pub struct FitTargets {
    pub m_robot: Vec<f64>,
    pub rows: Vec<(u64, Vec<f64>, Vec<f64>)>,
}

pub fn fit_targets(dir: &Path, twin: &mut facetwin_sim::FaceSim) -> Result<FitTargets> {
    let ds = Dataset::open(dir)?;
    let model = embedded();
    let nf = NeutralFit::calibrate(
        &model,
        twin,
        image_size(&ds)?,
        true,
        LAMBDA_SHAPE,
        LAMBDA_EXPRESSION,
    )?;
    targets(&ds, &nf)
}

/// Whether the dataset's samples carry 3D landmarks: some visible landmark of its first ok sample
/// away from the origin (a real robot's collection stores zeros).
pub fn has_3d_landmarks(ds: &Dataset) -> Result<bool> {
    let Some(meta) = ds.metadata(StatusFilter::Only(SampleStatus::Ok)).next() else {
        return Ok(false);
    };
    let s = meta?.sample;
    Ok(s.landmarks_world_m
        .iter()
        .zip(&s.landmarks_visible)
        .any(|(p, &v)| v && p.iter().any(|x| *x != 0.0)))
}

/// The targets of every ok sample of a dataset through a calibrated neutral fit.
pub fn targets(ds: &Dataset, nf: &NeutralFit) -> Result<FitTargets> {
    let (rows, _) = fit_all(ds, nf)?;
    Ok(FitTargets {
        m_robot: nf.neutral.params.shape.clone(),
        rows: rows
            .into_iter()
            .map(|r| (r.index, r.command.clone(), nf.representation(&r.fit)))
            .collect(),
    })
}
