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

use anyhow::{Context, Result};
use facetwin_models::head::{JOINT_GLOBAL, JOINT_JAW};
use facetwin_models::{FitOptions, Fitter, embedded};

use facetwin_recordings::{Dataset, SampleStatus, StatusFilter};

/// The fit with the robot's morphology held at its settled neutral face, and that face's own
/// expression to subtract (see the module docs).
pub struct NeutralFit {
    pub model: facetwin_models::HeadModel,
    pub opts: FitOptions,
    pub e_neutral: Vec<f64>,
    pub neutral: facetwin_models::FitResult,
    use_3d: bool,
}

impl NeutralFit {
    /// Settles the twin's neutral face and fits it at `size` px (shape free).
    pub fn calibrate(twin: &mut facetwin_sim::FaceSim, size: u32, use_3d: bool, lambda_shape: f64, lambda_expression: f64) -> Result<Self> {
        let model = embedded();
        let mut opts = FitOptions { lambda_shape, lambda_expression, lambda_pose: 1e-2, ..FitOptions::default() };
        twin.reset();
        let r = twin.settle(&facetwin_sim::SettleOptions { max_steps: 400, ..Default::default() })?;
        anyhow::ensure!(r.settled, "the twin's neutral face did not settle");
        let lm = twin.landmarks(size, size);
        let neutral = Fitter::new(&model).fit(&lm.pixels, &lm.visible, use_3d.then_some(lm.world_m.as_slice()), &opts).context("fitting the robot's neutral face")?;
        opts.fixed_shape = Some(neutral.params.shape.clone());
        Ok(Self { e_neutral: neutral.params.expression.clone(), model, opts, neutral, use_3d })
    }

    /// Fit of one face with the robot's shape held.
    pub fn fit(&self, px: &[[f64; 2]], visible: &[bool], world: &[[f64; 3]]) -> Result<facetwin_models::FitResult> {
        Ok(Fitter::new(&self.model).fit(px, visible, self.use_3d.then_some(world), &self.opts)?)
    }

    /// The ETM representation of a fit: AUs relative to the neutral face, then the jaw angle.
    pub fn representation(&self, r: &facetwin_models::FitResult) -> Vec<f64> {
        let mut e: Vec<f64> = r.params.expression.iter().zip(&self.e_neutral).map(|(a, b)| a - b).collect();
        e.push(r.params.pose.joints_aa_rad[JOINT_JAW][1]);
        e
    }
}

pub fn run(dir: &Path, out: &Path, use_3d: bool, lambda_shape: f64, lambda_expression: f64, twin: &mut facetwin_sim::FaceSim) -> Result<()> {
    let ds = Dataset::open(dir)?;
    // The robot's neutral face, at the dataset's image size.
    let size = ds.metadata(StatusFilter::All).next().transpose()?.map_or(224, |m| m.sample.camera.width_px);
    let nf = NeutralFit::calibrate(twin, size, use_3d, lambda_shape, lambda_expression)?;
    let (model, neutral, e_neutral) = (&nf.model, &nf.neutral, &nf.e_neutral);
    let tmp = out.with_extension("jsonl.tmp");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?);
    let names = |e: &[f64]| -> serde_json::Map<String, serde_json::Value> { model.expr_names.iter().zip(e).map(|(k, v)| (k.clone(), serde_json::json!(v))).collect() };
    writeln!(w, "{}", serde_json::json!({"neutral": true, "rms_px": neutral.rms_px, "expression_raw": names(e_neutral), "shape": neutral.params.shape}))?;
    let bar = indicatif::ProgressBar::new(ds.len());
    let (mut n, mut rms_sum, mut secs) = (0u64, 0.0, 0.0);
    for meta in ds.metadata(StatusFilter::Only(SampleStatus::Ok)) {
        let s = meta?.sample;
        let t = Instant::now();
        let r = nf.fit(&s.landmarks_px, &s.landmarks_visible, &s.landmarks_world_m).with_context(|| format!("sample {}", s.index))?;
        secs += t.elapsed().as_secs_f64();
        let relative: Vec<f64> = r.params.expression.iter().zip(e_neutral).map(|(a, b)| a - b).collect();
        let line = serde_json::json!({
            "index": s.index,
            "status": s.status.as_str(),
            "rms_px": r.rms_px,
            "iterations": r.iterations,
            "expression": names(&relative),
            "expression_raw": names(&r.params.expression),
            "jaw_rad": r.params.pose.joints_aa_rad[JOINT_JAW][1],
            "global_aa_rad": r.params.pose.joints_aa_rad[JOINT_GLOBAL],
        });
        writeln!(w, "{line}").with_context(|| format!("cannot write {}", tmp.display()))?;
        n += 1;
        rms_sum += r.rms_px;
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    drop(w);
    std::fs::rename(&tmp, out).with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "fitted {n} ok samples of {} ({}): mean reprojection rms {:.3} px, {:.2} ms per fit; wrote {}",
        dir.display(),
        if use_3d { "2D + 3D landmarks" } else { "2D landmarks" },
        rms_sum / n.max(1) as f64,
        secs * 1e3 / n.max(1) as f64,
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
    let tmp = std::env::temp_dir().join(format!("facetwin-fit-targets-{}.jsonl", std::process::id()));
    run(dir, &tmp, true, 0.1, 1.0, twin)?;
    let text = std::fs::read_to_string(&tmp).with_context(|| format!("cannot read {}", tmp.display()))?;
    let _ = std::fs::remove_file(&tmp);
    let model = embedded();
    let ds = Dataset::open(dir)?;
    let commands: std::collections::BTreeMap<u64, Vec<f64>> = ds.metadata(StatusFilter::Only(SampleStatus::Ok)).map(|m| m.map(|m| (m.sample.index, m.sample.command[..facetwin_mjcf::FACIAL_COUNT].to_vec()))).collect::<Result<_, _>>()?;
    let mut m_robot = Vec::new();
    let mut rows = Vec::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        if v["neutral"] == true {
            m_robot = v["shape"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
            continue;
        }
        let index = v["index"].as_u64().context("fit line without index")?;
        let mut e: Vec<f64> = model.expr_names.iter().map(|k| v["expression"][k].as_f64().unwrap_or(0.0)).collect();
        e.push(v["jaw_rad"].as_f64().unwrap_or(0.0));
        let a = commands.get(&index).cloned().with_context(|| format!("sample {index} has no command"))?;
        rows.push((index, a, e));
    }
    Ok(FitTargets { m_robot, rows })
}
