//! `facetwin imitate`: image → EDM → `e` → ETM → `a` → any `FaceBus` (through the safety layer).
//!
//! The EDM's expression (20 AUs, the human face's own, zero = neutral) and its jaw angle form the
//! ETM's input, as the fit's representation does on the twin (AUs relative to the robot's
//! neutral face, plus the jaw): zero means neutral in both. With the twin (`--bus twin`, the
//! default) each frame's result is rendered and written beside the input; on a serial bus the
//! command is sent and the reached state printed. Latency is reported per stage.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use facetwin_mjcf::FACIAL_COUNT;
use facetwin_models::etm;
use facetwin_sim::SettleOptions;
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{Command, FaceBus, Safe, SafetyConfig, TwinBus};

/// The ETM folder's config and the robot morphology it is conditioned on.
fn load_etm(dir: &Path) -> Result<(etm::Mlp, etm::EtmConfig, Vec<f32>)> {
    let cfg_path = dir.join("config.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cfg_path).with_context(|| format!("cannot read {}", cfg_path.display()))?)?;
    if v["kind"] != "etm" {
        bail!("{}: not an ETM (kind {}); train one with `facetwin train etm`", dir.display(), v["kind"]);
    }
    let cfg: etm::EtmConfig = serde_json::from_value(v["etm"].clone()).context("ETM config")?;
    let inv = PathBuf::from(v["inv"].as_str().context("ETM config without its ETM-INV folder")?);
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(inv.join("targets.json")).with_context(|| format!("cannot read {}/targets.json", inv.display()))?)?;
    let m_robot: Vec<f32> = t["m_robot"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).map(|x| x as f32).collect()).unwrap_or_default();
    Ok((etm::load(dir, &cfg.etm_dims())?, cfg, m_robot))
}

pub enum Target {
    Twin(Box<TwinBus>),
    Bus(Box<dyn FaceBus>),
}

pub fn run(images: &[PathBuf], edm_dir: &Path, etm_dir: &Path, target: Target, out: &Path) -> Result<()> {
    if images.is_empty() {
        bail!("no input images (--image FILE or --dir DIR with PNG files)");
    }
    let edm = crate::edm_cmd::EdmReader::load(edm_dir)?;
    let (etm_model, etm_cfg, m_robot) = load_etm(etm_dir)?;
    if etm_cfg.e_dims != edm.saved.edm.expr_dims + 1 || etm_cfg.m_dims != m_robot.len() {
        bail!("the ETM expects e of {} values (+{} morphology); the EDM gives {} AUs + jaw", etm_cfg.e_dims, etm_cfg.m_dims, edm.saved.edm.expr_dims);
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let (mut twin, mut bus) = match target {
        Target::Twin(t) => (Some(Safe::new(*t, SafetyConfig::default())?), None),
        Target::Bus(b) => (None, Some(Safe::new(b, SafetyConfig::default())?)),
    };
    let mut totals = [0.0f64; 5];
    for (k, path) in images.iter().enumerate() {
        let t0 = Instant::now();
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let img = crate::image::decode_png(&bytes).with_context(|| format!("{}: only PNG frames are read", path.display()))?;
        let t1 = Instant::now();
        let e = edm.read(std::slice::from_ref(&img))?.into_iter().next().context("no EDM prediction")?;
        let t2 = Instant::now();
        let mut e: Vec<f32> = e.iter().map(|v| *v as f32).collect();
        e.extend(&m_robot);
        let a = etm::predict(&etm_model, &[e], true);
        let Some(a) = a.first() else { bail!("no ETM prediction") };
        let mut cmd = facetwin_mjcf::actuators::neutral_command();
        for (slot, v) in cmd.iter_mut().zip(a.iter()).take(FACIAL_COUNT) {
            *slot = f64::from(*v);
        }
        let t3 = Instant::now();
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| format!("frame{k}"));
        let (t4, t5) = if let Some(tw) = twin.as_mut() {
            tw.command(&Command::all(&cmd))?;
            let r = tw.inner_mut().settle_at_goals(&SettleOptions::default())?;
            let t4 = Instant::now();
            let face = tw.inner_mut().sim_mut().render_rgb(img.width, img.height)?;
            let sheet = crate::faces::contact_sheet(&[(img, Vec::new(), Vec::new()), (face, Vec::new(), Vec::new())], 2);
            let o = out.join(format!("{stem}_imitated.png"));
            std::fs::write(&o, facetwin_sim::encode_png(&sheet)?).with_context(|| format!("cannot write {}", o.display()))?;
            println!("{}: {} (settled: {}, {} steps)", path.display(), o.display(), r.settled, r.steps);
            (t4, Instant::now())
        } else if let Some(b) = bus.as_mut() {
            b.command(&Command::all(&cmd))?;
            let settled = run_until_settled(b, 0.01, 10.0)?;
            let t4 = Instant::now();
            println!("{}: sent to {} (settled: {settled})", path.display(), b.describe().backend);
            (t4, t4)
        } else {
            bail!("no face to command")
        };
        let stages = [t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4];
        for (tot, d) in totals.iter_mut().zip(stages) {
            *tot += d.as_secs_f64() * 1e3;
        }
    }
    let n = images.len() as f64;
    println!(
        "latency per frame (ms, mean of {}): decode {:.1}, EDM {:.1}, ETM {:.2}, bus + settle {:.1}, render + write {:.1}",
        images.len(),
        totals[0] / n,
        totals[1] / n,
        totals[2] / n,
        totals[3] / n,
        totals[4] / n
    );
    Ok(())
}

/// The PNG files of a folder, sorted (a frame sequence).
pub fn frames_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"))).collect();
    v.sort();
    Ok(v)
}
