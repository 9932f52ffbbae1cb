//! The closed loop of Table III on the twin: a method's command → settle from rest → landmarks
//! (or the image, for `--target edm`) → the same reading of `e` the targets were made with →
//! the squared error against the target `e`, per sample. The twin renders with the dataset's
//! own anti-aliasing, so the EDM reads images like the ones its targets came from.

use std::path::Path;

use crate::error::{Context, Result, bail};
use facetwin_sim::{FaceSim, RgbImage, SettleOptions};

use crate::etm::Targets;

/// How the closed loop reads `e` from the twin: the targets' way.
pub enum Reader<'a> {
    // Both boxed: the readers are large (0.4 and 1.5 kB) and made once per table.
    Fit(Box<crate::fit::NeutralFit<'a>>),
    Edm(Box<crate::edm::EdmReader>),
}

/// The reader for targets `t` (the fit, or the EDM recorded in ETM-INV's config), calibrated
/// on the twin's neutral face at the dataset's image size and anti-aliasing.
pub fn reader<'a>(
    t: &Targets,
    inv_dir: &Path,
    twin: &mut FaceSim,
    head: &'a facetwin_models::HeadModel,
) -> Result<(Reader<'a>, u32)> {
    let obs = t.observation_or_dataset()?;
    obs.apply(twin);
    let size = obs.size_px;
    // The EDM folder as the ETM-INV records it, resolved (relative in the default models).
    let inv = facetwin_models::artefacts::EtmInvFolder::read(inv_dir)?;
    let r = match (t.target.as_str(), &inv.edm_dir) {
        ("edm", Some(dir)) => Reader::Edm(Box::new(
            crate::edm::EdmReader::load(dir)?.relative_to_twin(twin, size)?,
        )),
        ("edm", None) => bail!(
            "{}: target edm but no EDM recorded in its config",
            inv_dir.display()
        ),
        _ => Reader::Fit(Box::new(crate::fit::NeutralFit::calibrate(
            head,
            twin,
            size,
            true,
            crate::fit::LAMBDA_SHAPE,
            crate::fit::LAMBDA_EXPRESSION,
        )?)),
    };
    Ok((r, size))
}

/// `e` of the twin's face under `command` (facial actuators; the rest neutral), settled from rest.
pub fn expression_of(
    twin: &mut FaceSim,
    reader: &Reader<'_>,
    size: u32,
    command: &[f32],
) -> Result<Vec<f32>> {
    let mut cmd = facetwin_mjcf::actuators::neutral_command();
    for (slot, x) in cmd.iter_mut().zip(command) {
        *slot = f64::from(*x).clamp(0.0, 1.0);
    }
    twin.reset();
    twin.set_command(&cmd)?;
    twin.settle(&SettleOptions::default())?;
    let e = match reader {
        Reader::Fit(nf) => {
            let lm = twin.landmarks(size, size);
            nf.representation(&nf.fit(&lm.pixels, &lm.visible, &lm.world_m)?)
        }
        Reader::Edm(edm) => edm
            .read(&[twin.render_rgb(size, size)?])?
            .into_iter()
            .next()
            .context("EDM prediction")?,
    };
    Ok(e.iter().map(|x| *x as f32).collect())
}

/// Per-sample closed-loop expression MSE of each method's first `k` commands, and the twin's
/// faces under the first method's first `faces` commands (for the picture).
pub fn run(
    twin: &mut FaceSim,
    reader: &Reader<'_>,
    size: u32,
    methods: &[&[Vec<f32>]],
    targets: &[Vec<f32>],
    k: usize,
    faces: usize,
) -> Result<(Vec<Vec<f64>>, Vec<RgbImage>)> {
    let k = k.min(targets.len());
    let bar = indicatif::ProgressBar::new((k * methods.len()) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "closed loop [{elapsed_precise}] {wide_bar} {pos}/{len} settles  eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut per_method = Vec::with_capacity(methods.len());
    let mut first_faces = Vec::new();
    for (m, commands) in methods.iter().enumerate() {
        let mut errs = Vec::with_capacity(k);
        for (i, (a, target)) in commands.iter().zip(targets).take(k).enumerate() {
            let e = expression_of(twin, reader, size, a)?;
            errs.push(facetwin_models::metrics::row_mse_f32(&[e], std::slice::from_ref(target))[0]);
            if m == 0 && i < faces {
                first_faces.push(twin.render_rgb(size, size)?);
            }
            bar.inc(1);
        }
        per_method.push(errs);
    }
    bar.finish_and_clear();
    Ok((per_method, first_faces))
}
