//! `facetwin experiment sim2real`: how many real-robot samples does a twin-pretrained ETM-INV
//! need? The "real" robot is a described variant of the twin (not the training model): silicone
//! 1.6× stiffer, every anchor pad moved 1.5 mm (up on the left, down on the right of the face's
//! midline, outward on the midline ones) and the camera 1 cm higher. ETM-INV is pretrained on the
//! nominal twin, then fine-tuned with k ∈ {0, 50, 200, 1000} variant samples, and compared with
//! training on the same k variant samples alone; the error is ETM-INV's expression MSE on 200
//! held-out variant samples. Targets `e` come from the landmark fit, each robot calibrated on
//! its own neutral face. Writes `sim2real.md`, `sim2real.json` and `sim2real.png`.
//!
//! Fine-tuning uses a learning rate of its own ([`FINETUNE_LR`], 3e-5 against 1e-3 from
//! scratch). On the default run the fine-tuned MSE at k = 50 / 200 / 1000 was 0.0373 / 0.0381 /
//! 0.0265 at 1e-3, 0.0359 / 0.0345 / 0.0261 at 1e-4 and 0.0359 / 0.0345 / 0.0265 at 3e-5
//! (k = 0: 0.0442). On sequential datasets (`generate --sequential`) 1e-3 made the model worse
//! at k = 50 (0.0409 against 0.0258 at k = 0) and 3e-5 did not (0.0268); mixing the nominal
//! data back in (rehearsal) was no better there (0.0270).

use std::path::Path;

use anyhow::{Context, Result};
use facetwin_mjcf::Description;
use facetwin_models::etm::{self, EtmConfig, FitOptions};

use crate::generate::randomise::RandomiseConfig;
use crate::generate::sampler::SamplerConfig;
use crate::generate::{GenConfig, ModelSource, RunOptions};

/// The described variant ("real" robot stand-in): silicone 1.6x stiffer (the skin keeps its true
/// mass, so this is a stiffer skin, not a rescaled one), left pads 1.5 mm up and right pads
/// 1.5 mm down (the `_r` anchors are written out, so the right side really moves), camera 1 cm up.
pub fn variant(base: &Description) -> Description {
    let mut d = base.with_explicit_anchors();
    d.silicone.young_pa *= 1.6;
    for a in d.anchors.iter_mut() {
        a.uv_m[1] += if a.actuator.ends_with("_r") {
            -0.0015
        } else {
            0.0015
        };
    }
    d.camera.pos_m[2] += 0.01;
    d.camera.target_m[2] += 0.01;
    d
}

fn dataset(desc: &Description, out: &Path, samples: u64, seed: u64, cache: &Path) -> Result<()> {
    let cfg = GenConfig {
        sampler: SamplerConfig::default(),
        image_size_px: 128,
        antialias_samples: 0,
        depth: false,
        skin: false,
        settle_max_steps: 200,
        from_rest: true,
        warm_start: true,
        settle_disp_tol_m: facetwin_sim::SettleOptions::default().disp_tol_m,
        randomise: RandomiseConfig::default(),
        model: String::new(),
    };
    let opts = RunOptions {
        out: out.to_path_buf(),
        workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
        resume: out.join("manifest.json").exists(),
        force: false,
        partition: (0, 1),
        rerun: None,
        cache_dir: cache.to_path_buf(),
    };
    crate::generate::run(
        cfg,
        seed,
        samples,
        100,
        &ModelSource::Description(desc.clone()),
        &opts,
    )?;
    Ok(())
}

fn pairs(dir: &Path, desc: &Description, cache: &Path) -> Result<(Vec<Vec<f32>>, Vec<Vec<f32>>)> {
    let xml = facetwin_sim::materialise(desc, cache)?;
    let mut twin = facetwin_sim::FaceSim::load(&xml)?;
    let t = crate::fit_cmd::fit_targets(dir, &mut twin)?;
    let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
    Ok((
        t.rows.iter().map(|r| f(&r.1)).collect(),
        t.rows.iter().map(|r| f(&r.2)).collect(),
    ))
}

fn mse(p: &[Vec<f32>], t: &[Vec<f32>]) -> f64 {
    facetwin_models::metrics::mse_mae_f32(p, t).0
}

pub fn sim2real(
    out: &Path,
    nominal_samples: u64,
    variant_samples: u64,
    seed: u64,
    finetune_lr: f64,
    cache: &Path,
) -> Result<()> {
    anyhow::ensure!(
        finetune_lr.is_finite() && finetune_lr > 0.0,
        "--finetune-lr {finetune_lr}: expected a positive learning rate"
    );
    anyhow::ensure!(
        variant_samples >= 250 && nominal_samples >= 50,
        "sim2real needs at least 250 variant samples (200 are held out) and 50 nominal ones"
    );
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let nominal = Description::embedded();
    let real = variant(&nominal);
    eprintln!("twin (nominal) dataset ...");
    dataset(&nominal, &out.join("nominal"), nominal_samples, seed, cache)?;
    eprintln!("variant (\"real\" robot) dataset ...");
    dataset(
        &real,
        &out.join("variant"),
        variant_samples,
        seed + 1,
        cache,
    )?;
    let (na, ne) = pairs(&out.join("nominal"), &nominal, cache)?;
    let (va, ve) = pairs(&out.join("variant"), &real, cache)?;
    let pool = va.len().saturating_sub(200);
    let (test_a, test_e) = (va[pool..].to_vec(), ve[pool..].to_vec());
    let cfg = EtmConfig {
        a_dims: na[0].len(),
        e_dims: ne[0].len(),
        m_dims: 0,
        hidden: vec![256, 256],
        lambda_rec: 1.0,
    };
    let opts = FitOptions {
        epochs: 200,
        batch: 32,
        learning_rate: 1e-3,
        seed,
        patience: 15,
    };
    let (pre, _) = etm::train_inv(&cfg, &na, &ne, None, &opts, |_| {})?;
    let mut rows = Vec::new();
    for k in [0usize, 50, 200, 1000].into_iter().filter(|&k| k <= pool) {
        let fine = if k == 0 {
            mse(&etm::predict(&pre, &test_a, false), &test_e)
        } else {
            let ft = FitOptions {
                learning_rate: finetune_lr,
                ..opts.clone()
            };
            let (m, _) = etm::train_inv(&cfg, &va[..k], &ve[..k], Some(&pre), &ft, |_| {})?;
            mse(&etm::predict(&m, &test_a, false), &test_e)
        };
        let alone = if k < 10 {
            f64::NAN
        } else {
            let (m, _) = etm::train_inv(&cfg, &va[..k], &ve[..k], None, &opts, |_| {})?;
            mse(&etm::predict(&m, &test_a, false), &test_e)
        };
        eprintln!("k = {k:>4}: pretrained + fine-tuned {fine:.4}, variant only {alone:.4}");
        rows.push((k, fine, alone));
    }
    let mut md = format!(
        "# Sim-to-real: ETM-INV expression MSE on 200 held-out samples of the variant robot\n\nVariant: silicone ×1.6, anchors moved 1.5 mm, camera 1 cm higher (see `src/experiment.rs`). Pretraining: {} nominal twin samples; fine-tuning at learning rate {finetune_lr:e}.\n\n| k real samples | twin-pretrained + fine-tuned | trained on the k samples alone |\n|---|---|---|\n",
        na.len()
    );
    for (k, f, a) in &rows {
        md.push_str(&format!(
            "| {k} | {f:.4} | {} |\n",
            if a.is_nan() {
                "–".into()
            } else {
                format!("{a:.4}")
            }
        ));
    }
    std::fs::write(out.join("sim2real.md"), &md).context("cannot write sim2real.md")?;
    let json: Vec<_> = rows.iter().map(|(k, f, a)| serde_json::json!({"k": k, "pretrained_finetuned_mse": f, "variant_only_mse": if a.is_nan() { None } else { Some(*a) }})).collect();
    std::fs::write(
        out.join("sim2real.json"),
        serde_json::to_string_pretty(&json)?,
    )
    .context("cannot write sim2real.json")?;
    std::fs::write(
        out.join("sim2real.png"),
        facetwin_sim::encode_png(&plot(&rows))?,
    )
    .context("cannot write sim2real.png")?;
    print!("{md}");
    println!(
        "plot: {} (blue: pretrained + fine-tuned, red: variant only; x: the k values evenly spaced; y: MSE from 0)",
        out.join("sim2real.png").display()
    );
    Ok(())
}

/// A small line chart: x = the k values evenly spaced, y = MSE from 0 to the largest value.
fn plot(rows: &[(usize, f64, f64)]) -> facetwin_sim::RgbImage {
    let (w, h, m) = (480usize, 320usize, 30.0);
    let mut img = facetwin_sim::RgbImage {
        width: w as u32,
        height: h as u32,
        data: vec![255; w * h * 3],
    };
    let ymax = rows
        .iter()
        .flat_map(|r| [r.1, r.2])
        .filter(|v| v.is_finite())
        .fold(1e-9, f64::max)
        * 1.1;
    let xy = |i: usize, v: f64| -> (f64, f64) {
        (
            m + i as f64 * (w as f64 - 2.0 * m) / (rows.len() - 1).max(1) as f64,
            h as f64 - m - v / ymax * (h as f64 - 2.0 * m),
        )
    };
    let mut dot = |x: f64, y: f64, c: [u8; 3], r: i64| {
        for dy in -r..=r {
            for dx in -r..=r {
                let (px, py) = (x as i64 + dx, y as i64 + dy);
                if px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < h {
                    let o = (py as usize * w + px as usize) * 3;
                    img.data[o..o + 3].copy_from_slice(&c);
                }
            }
        }
    };
    for x in (m as usize)..(w - m as usize) {
        dot(x as f64, h as f64 - m, [0, 0, 0], 0);
    }
    for y in (m as usize)..(h - m as usize) {
        dot(m, y as f64, [0, 0, 0], 0);
    }
    for (series, colour) in [(1usize, [40u8, 90, 220]), (2, [220, 40, 40])] {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| {
                let v = if series == 1 { r.1 } else { r.2 };
                v.is_finite().then(|| xy(i, v))
            })
            .collect();
        for p in &pts {
            dot(p.0, p.1, colour, 3);
        }
        for s in pts.windows(2) {
            for t in 0..200 {
                let f = f64::from(t) / 200.0;
                dot(
                    s[0].0 + f * (s[1].0 - s[0].0),
                    s[0].1 + f * (s[1].1 - s[0].1),
                    colour,
                    1,
                );
            }
        }
    }
    img
}
