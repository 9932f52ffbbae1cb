//! `facetwin eval imitation --faces PROTOS --edm M --etm M --out DIR`: the paper's main
//! experiment, human → robot, measured on faces no model trained on.
//!
//! For every face of a prototype set (`faces generate --prototypes M`: seven expressions on M
//! morphologies, rendered with the twin's camera and renderer) the EDM reads `e_h`; the ETM maps
//! `[e_h, m_robot]` to a command, refined through the frozen ETM-INV when the ETM folder's
//! `refine.json` or `--refine-steps` asks, for the reading times the folder's or
//! `--expression-gain`'s gain ([`crate::transfer`]; the unrefined ETM is then a row
//! of its own); the twin settles under it from rest and is rendered as ETM-INV's dataset was
//! ([`facetwin_collect::observation`]); the same EDM, relative to the twin's neutral face rendered the same
//! way (as ETM-INV's targets were read), reads the twin's `e_t`. Reported:
//!
//! - **expression error**: MSE of `e_t` against `e_h` (AUs and jaw), and of its AUs against the
//!   synthetic human's true AUs;
//! - **recognisability**: a nearest-centroid classifier over `e`, fitted on the human readings
//!   `e_h` of each class, labels every `e_t`; accuracy over 7 classes and the confusion matrix;
//! - **morphology independence**: the RMS spread of one expression's commands across
//!   morphologies against the RMS spread between the expressions' mean commands;
//! - **baselines**: NN in landmark space (the human's 68 landmarks, centred and in inter-ocular
//!   units, matched to the nearest robot sample of `--dataset`, whose command is used: the
//!   landmark-based mapping the paper argues against), RG (uniform random commands) and the twin
//!   at neutral;
//! - **judged from outside**: the FER-2013 classifier of real photographs
//!   ([`facetwin_judging::faces`]) reads the human inputs (its ceiling on these faces) and each
//!   method's imitations, the twin rendered at the human pictures' size; accuracy with an interval
//!   over identities, and confusion matrices. Nothing here trains on it or chooses by it;
//! - `imitation.png`: per expression (columns), the human inputs (top rows) and the twin's
//!   imitations (bottom rows) for the first morphologies.

use std::path::Path;

use crate::error::{Context, Result, bail};
use facetwin_models::metrics::{class_means, class_rows, class_sums};
use facetwin_sim::{FaceSim, RgbImage, SettleOptions};

use crate::faces::PROTOTYPES;

/// Morphologies shown in the picture.
const PICTURE_MORPHOLOGIES: usize = 3;

/// One method's figures.
#[derive(serde::Serialize)]
struct MethodReport {
    method: String,
    expression_mse_vs_human_reading: f64,
    /// Mean cosine of the twin's reading against the human's, per face (0 where either is zero):
    /// whether the imitation moves the face in the human's direction, whatever its size.
    expression_cosine_vs_human_reading: f64,
    au_mse_vs_truth: f64,
    accuracy: f64,
    /// 95 % Wilson score interval of the accuracy over the faces.
    accuracy_95: [f64; 2],
    confusion: Vec<Vec<usize>>,
    within_expression_command_spread: f64,
    between_expression_command_spread: f64,
    /// Nearest-centroid accuracy of the imitations among themselves (each labelled by centroids of
    /// the *other* imitations): whether the twin's faces differ by expression at all, whatever
    /// the human's reading.
    separability_among_imitations: f64,
    /// The imitations judged from outside: the FER-2013 classifier of real photographs
    /// (`facetwin-judging`), which nothing in the pipeline trained on, chose by or refined against.
    judged_by_fer: facetwin_judging::faces::JudgedSet,
    /// The EDM's reading of each imitation (per face, in `imitation_faces.json` for ours).
    #[serde(skip)]
    e_twin: Vec<Vec<f64>>,
}

/// RMS spread of one class's rows around their mean (pooled over the `k` classes) and RMS
/// spread of the class means around theirs.
fn within_between_spread(rows: &[Vec<f64>], class: &[usize], k: usize) -> (f64, f64) {
    let within = (0..k)
        .map(|c| spread(&class_rows(rows, class, c)))
        .collect::<Vec<_>>();
    let (means, _) = class_means(rows, class, k);
    (
        (within.iter().map(|w| w * w).sum::<f64>() / k as f64).sqrt(),
        spread(&means.iter().collect::<Vec<_>>()),
    )
}

/// Leave-one-out nearest-centroid accuracy over `k` classes: each row is labelled by the class
/// centroids of all the other rows. With one face per expression and morphology, this leaves the
/// row's morphology out of its own class's centroid.
fn loo_nearest_centroid_accuracy(e: &[Vec<f64>], class: &[usize], k: usize) -> f64 {
    let (sum, count) = class_sums(e, class, k);
    let mut correct = 0usize;
    for (row, &c) in e.iter().zip(class) {
        let centroid = |j: usize| -> Option<Vec<f64>> {
            let n = count[j] - usize::from(j == c);
            (n > 0).then(|| {
                sum[j]
                    .iter()
                    .zip(row)
                    .map(|(s, x)| (s - if j == c { *x } else { 0.0 }) / n as f64)
                    .collect()
            })
        };
        let guess = (0..k)
            .filter_map(|j| centroid(j).map(|m| (j, sq(row, &m))))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(j, _)| j);
        correct += usize::from(guess == Some(c));
    }
    correct as f64 / e.len().max(1) as f64
}

fn sq(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / n as f64
}

/// RMS spread of `rows` around their mean.
fn spread(rows: &[&Vec<f64>]) -> f64 {
    let d = rows.first().map_or(0, |r| r.len());
    if rows.len() < 2 || d == 0 {
        return f64::NAN;
    }
    let n = rows.len() as f64;
    let mean: Vec<f64> = (0..d)
        .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
        .collect();
    (rows.iter().map(|r| sq(r, &mean)).sum::<f64>() / (n - 1.0)).sqrt()
}

/// Commands per face of one method, then its report.
#[allow(clippy::too_many_arguments)]
fn score(
    name: &str,
    commands: &[Vec<f64>],
    class: &[usize],
    e_human: &[Vec<f64>],
    e_truth: &[Vec<f64>],
    twin: &mut FaceSim,
    reader: &crate::edm::EdmReader,
    size: u32,
    fer: &FerJudging,
    faces: &mut Vec<RgbImage>,
) -> Result<MethodReport> {
    let k = PROTOTYPES.len();
    let mut e_twin = Vec::with_capacity(commands.len());
    let mut fer_readings = Vec::with_capacity(commands.len());
    for a in commands {
        let mut cmd = facetwin_mjcf::actuators::neutral_command();
        for (slot, x) in cmd.iter_mut().zip(a) {
            *slot = x.clamp(0.0, 1.0);
        }
        twin.reset();
        twin.set_command(&cmd)?;
        twin.settle(&SettleOptions::default())?;
        let img = twin.render_rgb(size, size)?;
        // The judge sees the imitation at the human pictures' size: one pipeline for both.
        let seen = if fer.picture_px == size {
            img.clone()
        } else {
            twin.render_rgb(fer.picture_px, fer.picture_px)?
        };
        fer_readings.push(fer.judge.read(seen.width, seen.height, &seen.data)?);
        e_twin.push(
            reader
                .read(std::slice::from_ref(&img))?
                .into_iter()
                .next()
                .context("EDM prediction")?,
        );
        faces.push(img);
    }
    // Nearest centroid over e, fitted on the human readings.
    let (centroid, _) = class_means(e_human, class, k);
    let mut confusion = vec![vec![0usize; k]; k];
    for (e, &c) in e_twin.iter().zip(class) {
        confusion[c][nearest(e, &centroid)] += 1;
    }
    let (within, between) = within_between_spread(commands, class, k);
    let accuracy = nearest_centroid_accuracy(&e_twin, &centroid, class);
    Ok(MethodReport {
        method: name.into(),
        expression_mse_vs_human_reading: mean_sq(&e_twin, e_human),
        expression_cosine_vs_human_reading: mean_cosine(&e_twin, e_human),
        // `sq` compares the common length: the AUs, since the truth has no jaw entry.
        au_mse_vs_truth: mean_sq(&e_twin, e_truth),
        accuracy,
        accuracy_95: wilson_95(accuracy, e_twin.len()),
        confusion,
        within_expression_command_spread: within,
        between_expression_command_spread: between,
        separability_among_imitations: loo_nearest_centroid_accuracy(&e_twin, class, k),
        judged_by_fer: facetwin_judging::faces::score(
            &fer_readings,
            &fer.truth,
            &fer.identity,
            FER_BOOTSTRAP_SEED,
        )?,
        e_twin,
    })
}

/// Seed of the identity bootstrap of the judge's accuracy.
const FER_BOOTSTRAP_SEED: u64 = 31;

/// The outside judge, the faces' true classes in its label order, and who each face is.
struct FerJudging {
    judge: facetwin_judging::faces::FaceJudge,
    /// Size of the human pictures, px: the judge sees the twin at this size too.
    picture_px: u32,
    truth: Vec<usize>,
    identity: Vec<usize>,
}

/// The judge's class of each prototype expression, by name (`anger` is its `angry`).
fn judge_classes(class: &[usize]) -> Result<Vec<usize>> {
    class
        .iter()
        .map(|&c| {
            let name = PROTOTYPES.get(c).map_or("?", |p| p.0);
            facetwin_judging::expressions::expected_class(name)
                .and_then(facetwin_instruments::judge::expression_index)
                .with_context(|| format!("prototype class {c} ({name}) is not one of the judge's"))
        })
        .collect()
}

/// Which identity (head shape) each face has: faces with the same shape coefficients share one.
fn identities(shape: &[f64], faces: usize) -> Vec<usize> {
    let d = shape.len() / faces.max(1);
    let mut seen: Vec<&[f64]> = Vec::new();
    (0..faces)
        .map(|i| {
            let row = &shape[i * d..(i + 1) * d];
            match seen.iter().position(|r| *r == row) {
                Some(j) => j,
                None => {
                    seen.push(row);
                    seen.len() - 1
                }
            }
        })
        .collect()
}

/// The judge's table: accuracy on the humans (its ceiling) and on each method's imitations.
fn fer_markdown(human: &facetwin_judging::faces::JudgedSet, reports: &[MethodReport]) -> String {
    let row = |name: &str, j: &facetwin_judging::faces::JudgedSet| {
        format!(
            "| {name} | {:.1} % [{:.1}, {:.1}] | {:.3} | {} |\n",
            100.0 * j.accuracy,
            100.0 * j.accuracy_95[0],
            100.0 * j.accuracy_95[1],
            j.mean_p_own,
            j.without_face
        )
    };
    let mut md = format!(
        "\n## Judged from outside\n\nThe same faces read by the FER-2013 expression classifier of real photographs (`facetwin-judging`, mean over 9 shifted crops of dlib's box): nothing in the pipeline trained on it or refines against it; the one choice it takes part in is whether an expression gain above 1 is kept, on the validation prototypes (`eval choose-mapping`). Its accuracy on the human inputs is its ceiling on these faces. Intervals: 95 % percentile bootstrap over the {} identities (a face's seven expressions share its head). Chance {:.1} %.\n\n| faces | judge's accuracy [95 %] | mean p(own class) | no face found |\n|---|---|---|---|\n",
        human.identities,
        100.0 / human.labels.len() as f64
    );
    md.push_str(&row("the human inputs (ceiling)", human));
    for r in reports {
        md.push_str(&row(&r.method, &r.judged_by_fer));
    }
    let confusion = |title: &str, j: &facetwin_judging::faces::JudgedSet| {
        let mut t = format!(
            "\n{title} (rows: the true expression, columns: the judge's top class):\n\n| | {} | no face |\n|---|{}---|\n",
            j.labels.join(" | "),
            "---|".repeat(j.labels.len())
        );
        for (c, row) in j.confusion.iter().enumerate() {
            t.push_str(&format!(
                "| {} | {} |\n",
                j.labels[c],
                row.iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(" | ")
            ));
        }
        t
    };
    md.push_str(&confusion("The judge on the human inputs", human));
    if let Some(r) = reports.first() {
        md.push_str(&confusion("The judge on our imitations", &r.judged_by_fer));
    }
    md
}

/// The 95 % Wilson score interval of a proportion `p` over `n` trials: a binomial interval that
/// stays inside [0, 1] at the few hundred faces of a prototype set. It treats the faces as
/// independent; faces of one morphology share a head, so it is if anything too narrow.
fn wilson_95(p: f64, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n) = (1.959_963_984_540_054_f64, n as f64);
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Mean over rows of the cosine of `a` against `b` (0 for a row where either is zero).
fn mean_cosine(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let cos = |x: &[f64], y: &[f64]| {
        let dot: f64 = x.iter().zip(y).map(|(p, q)| p * q).sum();
        let nx = x.iter().map(|p| p * p).sum::<f64>().sqrt();
        let ny = y.iter().map(|q| q * q).sum::<f64>().sqrt();
        if nx > 0.0 && ny > 0.0 {
            dot / (nx * ny)
        } else {
            0.0
        }
    };
    a.iter().zip(b).map(|(x, y)| cos(x, y)).sum::<f64>() / a.len().max(1) as f64
}

/// Mean squared distance between paired rows.
fn mean_sq(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| sq(x, y)).sum::<f64>() / a.len().max(1) as f64
}

/// The class whose centroid is nearest to `e` (the first on ties).
fn nearest(e: &[f64], centroid: &[Vec<f64>]) -> usize {
    (0..centroid.len())
        .min_by(|a, b| sq(e, &centroid[*a]).total_cmp(&sq(e, &centroid[*b])))
        .unwrap_or(0)
}

/// Accuracy of labelling each row by its nearest centroid.
fn nearest_centroid_accuracy(e: &[Vec<f64>], centroid: &[Vec<f64>], class: &[usize]) -> f64 {
    let correct = e
        .iter()
        .zip(class)
        .filter(|(x, c)| nearest(x, centroid) == **c)
        .count();
    correct as f64 / e.len().max(1) as f64
}

/// Robot samples of a dataset as (landmark representation, facial command), for the NN baseline.
fn robot_landmarks(dataset: &Path) -> Result<Vec<(Vec<f64>, Vec<f64>)>> {
    let ds = facetwin_recordings::Dataset::open(dataset)?;
    let mut out = Vec::new();
    for m in ds.metadata(facetwin_recordings::StatusFilter::Only(
        facetwin_recordings::SampleStatus::Ok,
    )) {
        let m = m?;
        let s = &m.sample;
        if s.landmarks_px.len() < 68 {
            continue;
        }
        let px: Vec<f64> = s
            .landmarks_px
            .iter()
            .take(68)
            .flat_map(|p| [p[0], p[1]])
            .collect();
        out.push((
            crate::eval::landmark_representation(&px),
            s.command[..facetwin_mjcf::FACIAL_COUNT].to_vec(),
        ));
    }
    if out.is_empty() {
        bail!(
            "{}: no ok sample with landmarks for the NN baseline",
            dataset.display()
        );
    }
    Ok(out)
}

/// Our row's figures of an `eval imitation` run (the first of `imitation.json`'s `methods`), for
/// the commands that choose by them without reading the files back.
#[derive(Clone, Debug, PartialEq)]
pub struct OursScore {
    /// Nearest-centroid accuracy of the imitations.
    pub accuracy: f64,
    /// MSE of the twin's reading against the human's.
    pub expression_mse_vs_human_reading: f64,
    /// Mean cosine of the twin's reading against the human's.
    pub expression_cosine_vs_human_reading: f64,
    /// The FER-2013 judge's accuracy on the imitations (its own class on top).
    pub fer_accuracy: f64,
    /// The judge's accuracy on the human inputs: its ceiling on these faces.
    pub fer_ceiling: f64,
    /// Every other row of the table, in its order: the unrefined ETM where ours is refined, then
    /// the baselines (NN in landmark space where a dataset was given, RG, the twin at neutral).
    pub others: Vec<MethodScore>,
}

/// One other row's figures (see [`OursScore`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MethodScore {
    pub method: String,
    pub accuracy: f64,
    pub expression_mse_vs_human_reading: f64,
    pub fer_accuracy: f64,
}

/// `facetwin eval imitation` (module docs): writes the reports into `out` and returns our row's
/// figures as `imitation.json` records them.
pub fn run(
    faces_dir: &Path,
    edm_dir: &Path,
    etm_dir: &Path,
    dataset: Option<&Path>,
    mapping: crate::transfer::MappingOverride,
    twin: &mut FaceSim,
    out: &Path,
) -> Result<OursScore> {
    let set = crate::prototype_set::PrototypeSet::open(faces_dir)?;
    let class = set.class.clone();
    let (eshape, e_true) = set.tensor("expression")?;
    let (_, lm) = set.tensor("landmarks_px")?;
    let (_, shape) = set.tensor("shape")?;
    let e_dim = eshape.get(1).copied().unwrap_or(0);
    let e_truth: Vec<Vec<f64>> = e_true
        .chunks_exact(e_dim.max(1))
        .map(<[f64]>::to_vec)
        .collect();
    let n = class.len();
    let human = set.images()?;
    let fer = FerJudging {
        judge: facetwin_judging::faces::FaceJudge::open_default()?,
        picture_px: human.first().map_or(96, |i| i.width),
        truth: judge_classes(&class)?,
        identity: identities(&shape, n),
    };
    let human_fer = facetwin_judging::faces::score(
        &human
            .iter()
            .map(|i| fer.judge.read(i.width, i.height, &i.data))
            .collect::<std::result::Result<Vec<_>, _>>()?,
        &fer.truth,
        &fer.identity,
        FER_BOOTSTRAP_SEED,
    )?;
    // The twin is observed as in the dataset its ETM-INV learned from (that dataset's image size
    // and anti-aliasing): the ETM's commands are meant to show what ETM-INV predicts for that
    // reading. Its faces are shown in the picture at the human faces' size.
    let picture_px = human.first().map_or(128, |i| i.width);
    let transfer = crate::transfer::Transfer::load(etm_dir, mapping)?;
    let obs = transfer.observation.with_context(|| {
        format!(
            "{}: its ETM-INV's targets do not record how their images were rendered and their \
             dataset cannot be opened; retrain it with `facetwin train etm-inv`",
            etm_dir.display()
        )
    })?;
    obs.apply(twin);
    let size = obs.size_px;
    let human_reader = crate::edm::EdmReader::load(edm_dir)?;
    let twin_reader = crate::edm::EdmReader::load(edm_dir)?.relative_to_twin(twin, size)?;
    let e_human = human_reader.read(&human)?;
    let to_f64 = |rows: Vec<Vec<f32>>| -> Vec<Vec<f64>> {
        rows.into_iter()
            .map(|a| a.into_iter().map(f64::from).collect())
            .collect()
    };
    let ours_f32 = transfer.commands(&e_human);
    // What the ETM expects the twin to show for its commands: the frozen ETM-INV's prediction.
    let e_expected = to_f64(transfer.expected(&ours_f32));
    let ours = to_f64(ours_f32);
    let steps = transfer.refine.steps;
    let gain = transfer.expression_gain;
    let etm = if gain == 1.0 {
        "EDM → ETM".to_string()
    } else {
        format!("EDM → ×{gain} → ETM")
    };
    let mut methods: Vec<(String, Vec<Vec<f64>>)> = if steps > 0 {
        vec![
            (format!("{etm}, refined ({steps} steps; ours)"), ours),
            (
                format!("{etm}, unrefined"),
                to_f64(transfer.etm_commands(&e_human)),
            ),
        ]
    } else {
        vec![(format!("{etm} (ours)"), ours)]
    };
    if let Some(ds) = dataset {
        let robot = robot_landmarks(ds)?;
        let nn = (0..n)
            .map(|i| {
                let rep = crate::eval::landmark_representation(&lm[i * 140..(i + 1) * 140]);
                robot
                    .iter()
                    .min_by(|a, b| sq(&a.0, &rep).total_cmp(&sq(&b.0, &rep)))
                    .map(|r| r.1.clone())
                    .unwrap_or_default()
            })
            .collect();
        methods.push(("NN in landmark space (robot dataset)".into(), nn));
    }
    let mut s = 0x9E37_79B9u64;
    let rg = (0..n)
        .map(|_| {
            (0..facetwin_mjcf::FACIAL_COUNT)
                .map(|_| {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (s >> 11) as f64 / (1u64 << 53) as f64
                })
                .collect()
        })
        .collect();
    methods.push(("RG (random commands)".into(), rg));
    let neutral: Vec<f64> =
        facetwin_mjcf::actuators::neutral_command()[..facetwin_mjcf::FACIAL_COUNT].to_vec();
    methods.push(("twin at neutral".into(), vec![neutral; n]));

    let bar = indicatif::ProgressBar::new(methods.len() as u64);
    let mut reports = Vec::new();
    let mut ours_faces = Vec::new();
    for (m, (name, commands)) in methods.iter().enumerate() {
        let mut faces = Vec::new();
        reports.push(score(
            name,
            commands,
            &class,
            &e_human,
            &e_truth,
            twin,
            &twin_reader,
            size,
            &fer,
            &mut faces,
        )?);
        if m == 0 {
            ours_faces = faces;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let names: Vec<&str> = PROTOTYPES.iter().map(|p| p.0).collect();
    let mut md = format!(
        "# Human → robot imitation on {} ({n} faces: {} expressions × {} morphologies no model trained on)\n\nEach human face → EDM → e → ETM (asked for e × the expression gain where the row shows one) → command (refined through ETM-INV where the row says so) → the twin, settled from rest and rendered as ETM-INV's dataset was → EDM (relative to the twin's neutral face) → e of the imitation. Accuracy: a nearest-centroid classifier over e, fitted on the human readings, labels each imitation (chance {:.0} %). Spreads: RMS of one expression's commands across morphologies (within) and of the expressions' mean commands (between).\n\n| method | e MSE vs the human's reading | e cosine vs the human's reading | AU MSE vs the human's true AUs | accuracy [95 % interval] | command spread within / between expressions |\n|---|---|---|---|---|---|\n",
        faces_dir.file_name().map_or_else(
            || faces_dir.display().to_string(),
            |d| d.to_string_lossy().into_owned()
        ),
        PROTOTYPES.len(),
        n / PROTOTYPES.len(),
        100.0 / PROTOTYPES.len() as f64
    );
    for r in &reports {
        md.push_str(&format!(
            "| {} | {:.4} | {:.3} | {:.4} | {:.1} % [{:.1}, {:.1}] | {:.3} / {:.3} |\n",
            r.method,
            r.expression_mse_vs_human_reading,
            r.expression_cosine_vs_human_reading,
            r.au_mse_vs_truth,
            100.0 * r.accuracy,
            100.0 * r.accuracy_95[0],
            100.0 * r.accuracy_95[1],
            r.within_expression_command_spread,
            r.between_expression_command_spread
        ));
    }
    let human_loo = loo_nearest_centroid_accuracy(&e_human, &class, PROTOTYPES.len());
    let truth_loo = loo_nearest_centroid_accuracy(&e_truth, &class, PROTOTYPES.len());
    let landmark_reps: Vec<Vec<f64>> = (0..n)
        .map(|i| crate::eval::landmark_representation(&lm[i * 140..(i + 1) * 140]))
        .collect();
    let landmark_loo = loo_nearest_centroid_accuracy(&landmark_reps, &class, PROTOTYPES.len());
    let (landmark_within, landmark_between) =
        within_between_spread(&landmark_reps, &class, PROTOTYPES.len());
    md.push_str(&format!(
        "\n**Where the chain breaks.** The same nearest-centroid classifier, each face left out of its own class's centroid, on the human inputs themselves: {:.1} % on the EDM's readings `e_h`, {:.1} % on the synthetic humans' true AUs, {:.1} % on their 68 landmarks (centred, inter-ocular units), whose spread within one expression across morphologies is {:.4} against {:.4} between the expressions' means. The imitations are judged against centroids of `e_h`, so when `e_h` hardly separates the expressions, neither can the imitations. On each method's imitations among themselves (centroids of the other imitations, not the humans'): {}. An imitation set that separates among itself but not against the human centroids reads the twin on another scale than the human (a domain gap); one that does not separate makes nearly the same face for every expression.\n",
        100.0 * human_loo,
        100.0 * truth_loo,
        100.0 * landmark_loo,
        landmark_within,
        landmark_between,
        reports
            .iter()
            .map(|r| format!("{} {:.1} %", r.method, 100.0 * r.separability_among_imitations))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let (centroid, _) = class_means(&e_human, &class, PROTOTYPES.len());
    let expected_accuracy = nearest_centroid_accuracy(&e_expected, &centroid, &class);
    let expected_mse_vs_human = mean_sq(&e_expected, &e_human);
    let inv_mse_on_imitations = reports
        .first()
        .map_or(f64::NAN, |r| mean_sq(&e_expected, &r.e_twin));
    md.push_str(&format!(
        "\n**What the ETM expected.** The frozen ETM-INV's prediction for our commands: e MSE {expected_mse_vs_human:.4} against the human's reading and {:.1} % accuracy under the same classifier, if the twin showed what ETM-INV predicts; ETM-INV's own error on these commands (prediction against the EDM's reading of the twin): e MSE {inv_mse_on_imitations:.4}. An expected accuracy far above the measured one means ETM-INV is wrong where the imitations go; a low one means the ETM cannot reach the human centroids through ETM-INV either.\n",
        100.0 * expected_accuracy
    ));
    if let Some(r) = reports.first() {
        md.push_str(&format!(
            "\nConfusion matrix of ours (rows: the human's expression, columns: the label of the imitation):\n\n| | {} |\n|---|{}\n",
            names.join(" | "),
            "---|".repeat(names.len())
        ));
        for (c, row) in r.confusion.iter().enumerate() {
            md.push_str(&format!(
                "| {} | {} |\n",
                names[c],
                row.iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(" | ")
            ));
        }
    }
    md.push_str(&fer_markdown(&human_fer, &reports));
    md.push_str("\n`imitation.png`: per expression (columns), the human inputs of the first morphologies (top rows) and the twin's imitations (bottom rows).\n");
    // The picture: rows of 7, humans then twins, for the first morphologies.
    let morph = (n / PROTOTYPES.len()).min(PICTURE_MORPHOLOGIES);
    let mut items = Vec::new();
    for set in [&human, &ours_faces] {
        for i in 0..morph * PROTOTYPES.len() {
            if let Some(img) = set.get(i) {
                items.push((
                    crate::image::resize(img, picture_px),
                    Vec::new(),
                    Vec::new(),
                ));
            }
        }
    }
    std::fs::write(
        out.join("imitation.png"),
        facetwin_sim::encode_png(&crate::plot::landmark_sheet(&items, PROTOTYPES.len())?)?,
    )
    .context("cannot write imitation.png")?;
    std::fs::write(out.join("imitation.md"), &md).context("cannot write imitation.md")?;
    std::fs::write(
        out.join("imitation.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "methods": reports,
            "refine_steps": steps,
            "expression_gain": gain,
            "human_judged_by_fer": human_fer,
            "human_readings_loo_accuracy": human_loo,
            "human_true_aus_loo_accuracy": truth_loo,
            "human_landmarks_loo_accuracy": landmark_loo,
            "human_landmarks_spread_within_between": [landmark_within, landmark_between],
            "ours_expected": {
                "accuracy": expected_accuracy,
                "expression_mse_vs_human_reading": expected_mse_vs_human,
                "etm_inv_mse_on_imitations": inv_mse_on_imitations,
            },
        }))?,
    )
    .context("cannot write imitation.json")?;
    // Per face, for ours: what the human showed, what the EDM read, what the ETM commanded and
    // what the EDM read back from the twin (to look at where a single face goes wrong).
    if let (Some(r), Some((_, commands))) = (reports.first(), methods.first()) {
        let faces: Vec<serde_json::Value> = (0..n)
            .map(|i| {
                serde_json::json!({
                    "expression": names[class[i]],
                    "e_true": e_truth[i],
                    "e_human": e_human[i],
                    "command": commands[i],
                    "e_twin": r.e_twin.get(i),
                    "e_expected": e_expected.get(i),
                })
            })
            .collect();
        std::fs::write(
            out.join("imitation_faces.json"),
            serde_json::to_string(&faces)?,
        )
        .context("cannot write imitation_faces.json")?;
    }
    print!("{md}");
    let ours = reports
        .first()
        .context("eval imitation: no method was scored")?;
    Ok(OursScore {
        accuracy: ours.accuracy,
        expression_mse_vs_human_reading: ours.expression_mse_vs_human_reading,
        expression_cosine_vs_human_reading: ours.expression_cosine_vs_human_reading,
        fer_accuracy: ours.judged_by_fer.accuracy,
        fer_ceiling: human_fer.accuracy,
        others: reports
            .iter()
            .skip(1)
            .map(|r| MethodScore {
                method: r.method.clone(),
                accuracy: r.accuracy,
                expression_mse_vs_human_reading: r.expression_mse_vs_human_reading,
                fer_accuracy: r.judged_by_fer.accuracy,
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::{loo_nearest_centroid_accuracy, wilson_95};

    #[test]
    fn the_accuracy_interval_is_the_wilson_interval_and_stays_in_the_unit_range() {
        // 95 of 140 (67.9 %): the Wilson interval is [59.7 %, 75.0 %].
        let [lo, hi] = wilson_95(95.0 / 140.0, 140);
        assert!(
            (lo - 0.5972).abs() < 5e-4 && (hi - 0.7505).abs() < 5e-4,
            "{lo} {hi}"
        );
        // At the edges it does not leave [0, 1] and does not collapse to a point.
        let [lo, hi] = wilson_95(1.0, 20);
        assert!(hi == 1.0 && lo > 0.8 && lo < 0.9, "{lo} {hi}");
        assert_eq!(wilson_95(0.5, 0), [0.0, 1.0]);
    }

    #[test]
    fn leave_one_out_accuracy_is_full_on_separated_classes_and_low_on_identical_ones() {
        // Three classes, four "morphologies" each, well apart.
        let mut e = Vec::new();
        let mut class = Vec::new();
        for m in 0..4 {
            for c in 0..3 {
                e.push(vec![10.0 * c as f64 + 0.1 * m as f64, 0.05 * m as f64]);
                class.push(c);
            }
        }
        assert_eq!(loo_nearest_centroid_accuracy(&e, &class, 3), 1.0);
        // Every face the same: leaving a face out moves nothing, ties go to the first class.
        let same = vec![vec![1.0, 1.0]; e.len()];
        let acc = loo_nearest_centroid_accuracy(&same, &class, 3);
        assert!((acc - 1.0 / 3.0).abs() < 1e-12, "{acc}");
    }

    #[test]
    fn leave_one_out_does_not_let_a_face_vote_for_itself() {
        // Class 0 near 0.05, class 1 near 5.05, and class 1's odd face at 2.2. With itself in its
        // class's centroid (4.1) it would be labelled class 1 (1.9 away against 2.15); left out,
        // the centroid is 5.05 (2.85 away) and it is labelled class 0.
        let e = vec![vec![0.0], vec![0.1], vec![5.0], vec![5.1], vec![2.2]];
        let class = vec![0, 0, 1, 1, 1];
        let acc = loo_nearest_centroid_accuracy(&e, &class, 2);
        assert!((acc - 4.0 / 5.0).abs() < 1e-12, "{acc}");
    }
}
