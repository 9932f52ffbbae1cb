//! `eval expressions`: what an expression classifier trained on photographs of people (FER-2013)
//! reads in the twin's face, for the expression presets and for a sweep of random commands.
//!
//! Each face is read as the mean over 9 crops of the detector's box shifted by up to
//! [`ExpressionOptions::shift_px`] (a 3×3 grid): a single crop's reading moves with the box by tens
//! of points. The sweep reports, per class, the highest probability any command reached and that
//! command, which says what the face can show at all, not what a preset happens to ask for.
//!
//! The presets are judged as the mechanism makes them: command → physics → render. Nothing here
//! changes the texture or shading.

use facetwin_instruments::{Detector, EXPRESSIONS, Gray, Judge, RgbView};
use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS, FACIAL_COUNT, neutral_command};
use facetwin_mjcf::presets::{PRESET_NAMES, preset};
use facetwin_sim::FaceSim;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::error::{JudgingError, Result};
use crate::observe::{Look, look};

#[derive(Clone, Debug, Serialize)]
pub struct ExpressionOptions {
    /// Side of the square robot-camera render, px.
    pub size_px: u32,
    /// Largest shift of the judge's crops, px (3×3 grid of −s, 0, s).
    pub shift_px: i64,
    /// Random commands of the sweep.
    pub sweep: usize,
    /// Most facial actuators active in one sweep command (at least one).
    pub sweep_max_active: usize,
    pub seed: u64,
}

impl Default for ExpressionOptions {
    fn default() -> Self {
        Self {
            size_px: 448,
            shift_px: 8,
            sweep: 200,
            sweep_max_active: 8,
            seed: 0,
        }
    }
}

/// The class a preset stands for, if it stands for one: a preset named for a class, or one of the
/// older names (`smile` is happy, `brows_lowered` the brow of anger).
pub fn expected_class(preset_name: &str) -> Option<&'static str> {
    let alias = match preset_name {
        "smile" => "happy",
        "brows_lowered" => "angry",
        "anger" => "angry",
        "happiness" => "happy",
        "sadness" => "sad",
        other => other,
    };
    EXPRESSIONS.iter().copied().find(|&e| e == alias)
}

/// The judge's reading of one face.
#[derive(Clone, Debug, Serialize)]
pub struct FaceReading {
    pub name: String,
    /// The class this face stands for, if any.
    pub expected: Option<String>,
    pub face_found: bool,
    /// Mean probabilities over the jittered crops, in `EXPRESSIONS` order (zeros when no face).
    pub probabilities: [f32; 7],
    pub top: String,
}

/// The best the sweep reached for one class.
#[derive(Clone, Debug, Serialize)]
pub struct ClassBest {
    pub class: String,
    pub best_probability: f32,
    /// The sweep sample that reached it, and its active facial actuators (name, command).
    pub sample: usize,
    pub command: Vec<(String, f64)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ExpressionReport {
    pub options: ExpressionOptions,
    pub labels: [&'static str; 7],
    pub presets: Vec<FaceReading>,
    /// Sweep commands in which the detector found no face.
    pub sweep_without_face: usize,
    pub best: Vec<ClassBest>,
}

/// The looks behind the report, for pictures: each preset's and each class's best sweep look.
pub struct ExpressionLooks {
    pub presets: Vec<Look>,
    pub best: Vec<Option<Look>>,
}

/// The sweep's commands: 1..=max_active facial actuators drawn without replacement, each at a
/// uniform command in [0, 1]; the rest at neutral. Same seed, same commands.
pub fn sweep_commands(opts: &ExpressionOptions) -> Vec<[f64; ACTUATOR_COUNT]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let max_active = opts.sweep_max_active.clamp(1, FACIAL_COUNT);
    (0..opts.sweep)
        .map(|_| {
            let mut a = neutral_command();
            let k = rng.random_range(1..=max_active);
            let mut idx: Vec<usize> = (0..FACIAL_COUNT).collect();
            for j in 0..k {
                let pick = rng.random_range(j..FACIAL_COUNT);
                idx.swap(j, pick);
                a[idx[j]] = rng.random_range(0.0..=1.0);
            }
            a
        })
        .collect()
}

fn read(judge: &Judge, l: &Look, shift_px: i64) -> Result<Option<[f32; 7]>> {
    let Some(f) = &l.face else {
        return Ok(None);
    };
    let gray = Gray::from_rgb(&RgbView::new(l.image.width, l.image.height, &l.image.data)?);
    Ok(Some(
        judge.judge_detected(&gray, f, shift_px)?.probabilities,
    ))
}

fn top(p: &[f32; 7]) -> &'static str {
    let mut best = 6;
    for (i, &v) in p.iter().enumerate() {
        if v > p[best] {
            best = i;
        }
    }
    EXPRESSIONS[best]
}

/// Runs the evaluation on the loaded twin.
pub fn evaluate(
    sim: &mut FaceSim,
    detector: &Detector,
    judge: &Judge,
    opts: &ExpressionOptions,
    mut progress: impl FnMut(&str),
) -> Result<(ExpressionReport, ExpressionLooks)> {
    if opts.shift_px < 0 || opts.sweep_max_active == 0 {
        return Err(JudgingError::BadOption {
            what: "crop shift and active actuators",
            expected: "a shift ≥ 0 px and at least 1 active actuator",
            got: format!("{} px, {}", opts.shift_px, opts.sweep_max_active),
        });
    }
    let mut presets = Vec::new();
    let mut preset_looks = Vec::new();
    for name in PRESET_NAMES {
        progress(name);
        let Some(cmd) = preset(name) else { continue };
        let l = look(sim, detector, &cmd, opts.size_px, name)?;
        let p = read(judge, &l, opts.shift_px)?;
        presets.push(FaceReading {
            name: name.to_string(),
            expected: expected_class(name).map(str::to_string),
            face_found: p.is_some(),
            probabilities: p.unwrap_or([0.0; 7]),
            top: p.map_or("no face", |p| top(&p)).to_string(),
        });
        preset_looks.push(l);
    }
    // Per class: the highest probability and the sweep sample that reached it.
    let mut best: [Option<(f32, usize)>; 7] = [None; 7];
    let mut without_face = 0;
    let commands = sweep_commands(opts);
    for (k, cmd) in commands.iter().enumerate() {
        progress(&format!("sweep {}/{}", k + 1, commands.len()));
        let l = look(
            sim,
            detector,
            cmd,
            opts.size_px,
            &format!("sweep command {k}"),
        )?;
        let Some(p) = read(judge, &l, opts.shift_px)? else {
            without_face += 1;
            continue;
        };
        for (b, &v) in best.iter_mut().zip(&p) {
            if b.is_none_or(|(bv, _)| v > bv) {
                *b = Some((v, k));
            }
        }
    }
    let neutral = neutral_command();
    let mut best_report = Vec::new();
    let mut best_looks = Vec::new();
    for (c, b) in best.iter().enumerate() {
        let Some((p, k)) = *b else {
            best_looks.push(None);
            continue;
        };
        best_report.push(ClassBest {
            class: EXPRESSIONS[c].to_string(),
            best_probability: p,
            sample: k,
            command: ACTUATORS[..FACIAL_COUNT]
                .iter()
                .filter(|a| commands[k][a.index] != neutral[a.index])
                .map(|a| (a.name.to_string(), commands[k][a.index]))
                .collect(),
        });
        let what = format!("best {} (sweep command {k})", EXPRESSIONS[c]);
        best_looks.push(Some(look(
            sim,
            detector,
            &commands[k],
            opts.size_px,
            &what,
        )?));
    }
    Ok((
        ExpressionReport {
            options: opts.clone(),
            labels: EXPRESSIONS,
            presets,
            sweep_without_face: without_face,
            best: best_report,
        },
        ExpressionLooks {
            presets: preset_looks,
            best: best_looks,
        },
    ))
}
