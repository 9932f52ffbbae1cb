//! What `experiment sim2real` writes: the markdown table (the README's), the JSON with every
//! seed's number and chosen learning rate, the figure, and the identification's recovery of the
//! variant's parameters (known here, because the "real" robot is a description).
//!
//! Every cell gives the mean over seeds ± their sd and the 95 % bootstrap interval over the test
//! samples ([`super::cell`]); the baselines' rows sit under the arms', and each arm is compared
//! with each baseline by the paired bootstrap interval of their per-sample difference
//! ([`compare`]): the report names every baseline that ties or beats an arm.

use crate::error::Result;
use facetwin_mjcf::Description;

use super::cell::{Cell, interval, mean_sd, seed_mean};
use crate::plot::{LineChart, Point, Series, XAxis, line_chart};
use facetwin_collect::identify::params::{CameraPose, Space, angle_between};
use facetwin_collect::identify::{Identified, LandmarkError};

pub struct Report<'a> {
    pub variant_name: String,
    /// How the variant's samples are labelled (its exact landmarks or the detector's).
    pub landmarks: facetwin_collect::identify::detector_space::LandmarkSpace,
    /// Detector labels fitted to their 2D points alone (else with the variant's exact 3D too).
    pub labels_2d_only: bool,
    /// What the variant's frames vary in (`generate --randomise` kinds; empty: plain renders).
    pub variant_look: Vec<String>,
    pub nominal_train: usize,
    pub nominal_test: usize,
    pub variant_test: usize,
    pub ks: Vec<usize>,
    pub seeds: u64,
    /// The twin-pretrained model on the twin's test samples, per seed.
    pub floor: Cell,
    /// The identified-twin-pretrained model on the identified twin's test samples.
    pub id_floor: Cell,
    pub arms: Vec<(&'a str, Vec<Cell>)>,
    /// The trivial baselines ([`super::baselines`]), one cell per k.
    pub baselines: Vec<(&'a str, Vec<Cell>)>,
    /// How many test samples have exact-landmark targets too (`None`: the variant's labels are
    /// its exact landmarks, so there is no second evaluation).
    pub exact_test: Option<usize>,
    /// Each of those samples' detector-label targets scored against its exact-landmark ones, and
    /// the part of their MSE that is one offset shared by every sample.
    pub label_noise: Option<(Vec<f64>, f64)>,
    pub id: &'a Identified,
    pub space: &'a Space,
    pub truth: &'a Description,
}

fn ms(v: &[f64]) -> String {
    if v.is_empty() {
        return "–".into();
    }
    let (m, s) = mean_sd(v);
    format!("{m:.4} ± {s:.4}")
}

fn ci(c: Option<[f64; 2]>) -> String {
    c.map_or(String::new(), |[l, h]| format!(" [{l:.4}, {h:.4}]"))
}

/// Which predictor the test samples favour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The arm's error is lower: the difference's interval lies below 0.
    ArmBetter,
    /// The interval holds 0.
    Tie,
    /// The baseline's error is lower: the interval lies above 0.
    BaselineBetter,
}

/// An arm against a baseline on the same test samples: the mean of the per-sample difference
/// `arm − baseline` (the arm's errors averaged over its seeds first), its 95 % paired bootstrap
/// interval, and what that interval says.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Comparison {
    pub diff: f64,
    pub diff_ci95: [f64; 2],
    pub verdict: Verdict,
}

/// Compares per-sample errors (`arm[seed][sample]`, `baseline[0][sample]`); `None` when either
/// is empty or they scored different samples.
pub fn compare(arm: &[Vec<f64>], baseline: &[Vec<f64>]) -> Option<Comparison> {
    let (a, b) = (seed_mean(arm), seed_mean(baseline));
    if a.is_empty() || a.len() != b.len() {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x - y).collect();
    let [lo, hi] = interval(&d)?;
    Some(Comparison {
        diff: d.iter().sum::<f64>() / d.len() as f64,
        diff_ci95: [lo, hi],
        verdict: if hi < 0.0 {
            Verdict::ArmBetter
        } else if lo > 0.0 {
            Verdict::BaselineBetter
        } else {
            Verdict::Tie
        },
    })
}

/// Which targets a table scores against.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Targets {
    /// The variant's test labels (the detector's, or its exact landmarks without a detector).
    Labels,
    /// The exact-landmark targets of the same test samples.
    Exact,
}

impl Targets {
    fn mse(self, c: &Cell) -> &[f64] {
        match self {
            Targets::Labels => &c.test_mse,
            Targets::Exact => &c.test_mse_exact,
        }
    }
    fn se(self, c: &Cell) -> &[Vec<f64>] {
        match self {
            Targets::Labels => &c.test_se,
            Targets::Exact => &c.exact_se,
        }
    }
    fn ci95(self, c: &Cell) -> Option<[f64; 2]> {
        interval(&seed_mean(self.se(c)))
    }
    fn key(self) -> &'static str {
        match self {
            Targets::Labels => "test_labels",
            Targets::Exact => "exact_landmarks",
        }
    }
}

/// An arm's cell: mean ± sd over seeds [95 % bootstrap interval over test samples].
fn arm_cell(c: &Cell, t: Targets) -> String {
    if t.mse(c).is_empty() {
        return "–".into();
    }
    format!("{}{}", ms(t.mse(c)), ci(t.ci95(c)))
}

/// A baseline's cell: its one MSE [95 % bootstrap interval].
fn baseline_cell(c: &Cell, t: Targets) -> String {
    match t.mse(c).first() {
        None => "–".into(),
        Some(m) => format!("{m:.4}{}", ci(t.ci95(c))),
    }
}

/// How far a description's parameters are from the truth's.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Distance {
    pub anchor_offset_mm: f64,
    pub pull_deg: f64,
    pub membrane_ratio: f64,
    pub jaw_kp_ratio: f64,
    /// The soft tissue's foundation stiffness `E/t`, ratio to the truth's.
    pub foundation_ratio: f64,
    /// The couplers' stiffness, ratio to the truth's (NaN when either has rigid pads).
    pub coupler_ratio: f64,
    pub camera_pos_mm: f64,
    pub camera_axis_deg: f64,
    pub fovy_deg: f64,
}

pub fn distance(d: &Description, truth: &Description) -> Distance {
    let (a, t) = (d.all_anchors(), truth.all_anchors());
    let n = a.len().max(1) as f64;
    let off = a
        .iter()
        .zip(&t)
        .map(|(x, y)| (x.uv_m[0] - y.uv_m[0]).hypot(x.uv_m[1] - y.uv_m[1]) * 1e3)
        .sum::<f64>()
        / n;
    let pull = a
        .iter()
        .zip(&t)
        .map(|(x, y)| angle_between(x.pull, y.pull).to_degrees())
        .sum::<f64>()
        / n;
    let (c, ct) = (CameraPose::of(&d.camera), CameraPose::of(&truth.camera));
    let dp = [0, 1, 2].map(|i| c.pos_m[i] - ct.pos_m[i]);
    Distance {
        anchor_offset_mm: off,
        pull_deg: pull,
        membrane_ratio: (d.silicone.young_pa * d.silicone.thickness_m)
            / (truth.silicone.young_pa * truth.silicone.thickness_m),
        jaw_kp_ratio: d.sim.jaw_kp / truth.sim.jaw_kp,
        foundation_ratio: (d.tissue.young_pa / d.tissue.thickness_m)
            / (truth.tissue.young_pa / truth.tissue.thickness_m),
        coupler_ratio: match (d.sim.coupler_n_per_m, truth.sim.coupler_n_per_m) {
            (Some(a), Some(b)) => a / b,
            _ => f64::NAN,
        },
        camera_pos_mm: (dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]).sqrt() * 1e3,
        camera_axis_deg: angle_between(c.forward(), ct.forward()).to_degrees(),
        fovy_deg: (d.camera.fovy_deg - truth.camera.fovy_deg).abs(),
    }
}

fn err(e: &Option<LandmarkError>) -> String {
    e.map_or("–".into(), |e| e.describe())
}

impl Report<'_> {
    fn cell(&self, arm: usize, k: usize) -> Option<&Cell> {
        let ki = self.ks.iter().position(|&x| x == k)?;
        self.arms.get(arm).and_then(|a| a.1.get(ki))
    }

    /// The k table: the arms' rows, then the baselines'.
    fn k_table(&self, t: Targets) -> String {
        let mut md = String::from("| k variant samples |");
        for k in &self.ks {
            md.push_str(&format!(" {k} |"));
        }
        md.push_str("\n|---|");
        for _ in &self.ks {
            md.push_str("---|");
        }
        md.push('\n');
        for (name, cells) in &self.arms {
            md.push_str(&format!("| {name} |"));
            for c in cells {
                md.push_str(&format!(" {} |", arm_cell(c, t)));
            }
            md.push('\n');
        }
        for (name, cells) in &self.baselines {
            md.push_str(&format!("| {name} |"));
            for c in cells {
                md.push_str(&format!(" {} |", baseline_cell(c, t)));
            }
            md.push('\n');
        }
        md
    }

    /// Every (k, arm, baseline) with both scored, and their comparison.
    fn comparisons(&self, t: Targets) -> Vec<(usize, &str, &str, Comparison)> {
        let mut out = Vec::new();
        for (ki, &k) in self.ks.iter().enumerate() {
            for (an, ac) in &self.arms {
                let Some(a) = ac.get(ki) else { continue };
                for (bn, bc) in &self.baselines {
                    let Some(b) = bc.get(ki) else { continue };
                    if let Some(c) = compare(t.se(a), t.se(b)) {
                        out.push((k, *an, *bn, c));
                    }
                }
            }
        }
        out
    }

    /// Every pair of arms scored at the same k: `(k, first, second, first − second)`.
    fn arm_pairs(&self, t: Targets) -> Vec<(usize, &str, &str, Comparison)> {
        let mut out = Vec::new();
        for (ki, &k) in self.ks.iter().enumerate() {
            for (i, (an, ac)) in self.arms.iter().enumerate() {
                for (bn, bc) in &self.arms[i + 1..] {
                    let (Some(a), Some(b)) = (ac.get(ki), bc.get(ki)) else {
                        continue;
                    };
                    if let Some(c) = compare(t.se(a), t.se(b)) {
                        out.push((k, *an, *bn, c));
                    }
                }
            }
        }
        out
    }

    /// The arms against each other, paired over the same test samples.
    fn arms_table(&self, t: Targets) -> String {
        let pairs = self.arm_pairs(t);
        if pairs.is_empty() {
            return String::new();
        }
        let mut md = String::from(
            "**Arms against each other** (paired like the baselines: per test sample the first arm's error minus the second's, each averaged over its seeds):\n\n| k | first − second | difference [95 %] | lower |\n|---|---|---|---|\n",
        );
        for (k, a, b, c) in pairs {
            md.push_str(&format!(
                "| {k} | {a} − {b} | {:+.4} [{:+.4}, {:+.4}] | {} |\n",
                c.diff,
                c.diff_ci95[0],
                c.diff_ci95[1],
                match c.verdict {
                    Verdict::ArmBetter => a,
                    Verdict::Tie => "tie",
                    Verdict::BaselineBetter => b,
                }
            ));
        }
        md.push('\n');
        md
    }

    /// Where a baseline ties or beats an arm, in words.
    fn versus(&self, t: Targets) -> String {
        let short = |n: &str| n.trim_start_matches("baseline: ").to_string();
        let mean_of = |name: &str, ki: usize, rows: &[(&str, Vec<Cell>)]| -> String {
            rows.iter()
                .find(|r| r.0 == name)
                .and_then(|r| r.1.get(ki))
                .map_or("–".into(), |c| format!("{:.4}", mean_sd(t.mse(c)).0))
        };
        let all = self.comparisons(t);
        let mut md = format!(
            "**Baselines against the arms** ({}; per test sample the arm's error, averaged over its seeds, minus the baseline's, and the 95 % paired bootstrap interval of that difference's mean; a tie is an interval that holds 0): ",
            match t {
                Targets::Labels => "on the test labels",
                Targets::Exact => "against the exact-landmark targets",
            }
        );
        let not_beaten: Vec<_> = all
            .iter()
            .filter(|c| c.3.verdict != Verdict::ArmBetter)
            .collect();
        if all.is_empty() {
            md.push_str("nothing to compare.\n\n");
            return md;
        }
        if not_beaten.is_empty() {
            md.push_str("no baseline ties or beats an arm at any k.");
            if let Some(c) = all
                .iter()
                .max_by(|x, y| x.3.diff_ci95[1].total_cmp(&y.3.diff_ci95[1]))
            {
                md.push_str(&format!(
                    " The closest: {} at k = {} beats *{}* by {:.4} [{:.4}, {:.4}].",
                    c.1,
                    c.0,
                    short(c.2),
                    -c.3.diff,
                    -c.3.diff_ci95[1],
                    -c.3.diff_ci95[0]
                ));
            }
            md.push_str("\n\n");
            return md;
        }
        md.push_str(&format!(
            "{} of the {} pairs are not won by the arm:\n\n",
            not_beaten.len(),
            all.len()
        ));
        for c in &not_beaten {
            let ki = self.ks.iter().position(|&x| x == c.0).unwrap_or(0);
            md.push_str(&format!(
                "- k = {}: *{}* ({}) **{}** {} ({}): arm − baseline {:+.4} [{:+.4}, {:+.4}].\n",
                c.0,
                short(c.2),
                mean_of(c.2, ki, &self.baselines),
                match c.3.verdict {
                    Verdict::Tie => "ties",
                    _ => "beats",
                },
                c.1,
                mean_of(c.1, ki, &self.arms),
                c.3.diff,
                c.3.diff_ci95[0],
                c.3.diff_ci95[1]
            ));
        }
        md.push_str("\nIn every other pair the arm's error is the lower.\n\n");
        md
    }

    /// How far a result moves across seeds, against how far across test samples.
    fn spreads(&self) -> String {
        let mut sds = Vec::new();
        let mut half = Vec::new();
        let mut worst: Option<(f64, &str, usize)> = None;
        for (name, cells) in &self.arms {
            for (k, c) in self.ks.iter().zip(cells) {
                if c.is_empty() {
                    continue;
                }
                let sd = c.mean_sd().1;
                sds.push(sd);
                if worst.is_none_or(|w| sd > w.0) {
                    worst = Some((sd, name, *k));
                }
                if let Some([lo, hi]) = c.ci95() {
                    half.push((hi - lo) / 2.0);
                }
            }
        }
        let (Some(w), false) = (worst, half.is_empty()) else {
            return String::new();
        };
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (min_sd, max_sd) = (
            sds.iter().copied().fold(f64::INFINITY, f64::min),
            sds.iter().copied().fold(0.0, f64::max),
        );
        let (min_h, max_h) = (
            half.iter().copied().fold(f64::INFINITY, f64::min),
            half.iter().copied().fold(0.0, f64::max),
        );
        let (msd, mh) = (med(&mut sds), med(&mut half));
        format!(
            "**Seeds against test samples.** Across the {} training seeds an arm's MSE has an sd of {:.4}-{:.4} (the largest: {} at k = {}); the half-widths of the 95 % intervals over the test samples are {:.4}-{:.4}. The median half-width is {}× the median sd: a result moves {} with another draw of test samples than with another seed.\n\n",
            self.seeds,
            min_sd,
            max_sd,
            w.1,
            w.2,
            min_h,
            max_h,
            if msd > 0.0 {
                format!("{:.1}", mh / msd)
            } else {
                "∞".into()
            },
            if mh > msd { "more" } else { "less" }
        )
    }

    /// The second evaluation: every arm and baseline against the exact-landmark targets.
    fn exact_section(&self) -> String {
        let Some(n) = self.exact_test else {
            return String::new();
        };
        let mut md = format!(
            "## Against the exact-landmark targets of the same test samples\n\nThe variant is simulated, so each of its {n} test samples also has targets from its exact landmarks (the landmark fit of its vertex projections, `OUT/variant/`), beside the targets from the detector's points that every number above is scored on. The same models and baselines, trained and chosen on the detector's labels as above, scored against the exact targets:\n\n"
        );
        md.push_str(&self.k_table(Targets::Exact));
        if let Some((l, offset)) = &self.label_noise {
            let m = l.iter().sum::<f64>() / l.len().max(1) as f64;
            md.push_str(&format!(
                "\nThe test labels themselves (the targets from the detector's points) scored against the exact targets: **{m:.4}**{}, the labels' own error; {offset:.4} of it ({:.0} %) is one offset shared by every sample (the squared mean difference), the rest varies from sample to sample.",
                ci(interval(l)),
                100.0 * offset / m.max(1e-12)
            ));
        }
        if let Some((ki, k)) = self.ks.iter().enumerate().next_back() {
            let parts: Vec<String> = self
                .arms
                .iter()
                .filter_map(|(name, cells)| {
                    let c = cells.get(ki)?;
                    (!c.is_empty() && !c.test_mse_exact.is_empty()).then(|| {
                        format!(
                            "{name} {:.4} on the detector's labels, {:.4} against the exact targets",
                            mean_sd(&c.test_mse).0,
                            mean_sd(&c.test_mse_exact).0
                        )
                    })
                })
                .collect();
            if !parts.is_empty() {
                md.push_str(&format!(" At k = {k}: {}.", parts.join("; ")));
            }
        }
        md.push_str("\n\n");
        md.push_str(&self.versus(Targets::Exact));
        md.push_str(&self.arms_table(Targets::Exact));
        md
    }

    pub fn markdown(&self) -> String {
        let mut md = format!(
            "# Sim-to-real: ETM-INV expression MSE, mean ± sd over {} seeds [95 % bootstrap interval over the test samples], with trivial baselines\n\n\
             \"Real\" robot: `{}`{}. Pretraining: {} twin samples (train + validation split); floor on the twin's {} test samples; every other number on the variant's {} test samples, which never train or select anything. Learning rates are chosen per arm, k and seed on the validation part of the k samples (fine-tuning from {:?}, from scratch {:?}); epochs by early stopping inside the training part.\n\n",
            self.seeds,
            self.variant_name,
            if self.variant_look.is_empty() {
                String::new()
            } else {
                format!(
                    ", its frames varied in {} as a real camera's are",
                    self.variant_look.join(", ")
                )
            } + match self.landmarks {
                facetwin_collect::identify::detector_space::LandmarkSpace::Exact =>
                    ", labelled by its exact landmarks (vertex projections)",
                facetwin_collect::identify::detector_space::LandmarkSpace::Detector =>
                    if !self.labels_2d_only {
                        ", labelled as a real collection would be: the 68-point detector on its frames, for identify (the twin's renders detected alike) and for the fine-tuning and test targets, their expressions relative to the robot's neutral frame read through the same detector (the fit also uses the variant's exact 3D landmarks, which a real collection does not have); the twin's pretraining data keeps its exact landmarks"
                    } else {
                        ", labelled as a real collection would be: the 68-point detector on its frames, for identify (the twin's renders detected alike) and for the fine-tuning and test targets, their expressions fitted to the detected 2D points alone, relative to the robot's neutral frame read through the same detector; the twin's pretraining data keeps its exact landmarks"
                    },
            },
            self.nominal_train,
            self.nominal_test,
            self.variant_test,
            super::arms::FINETUNE_GRID,
            super::arms::SCRATCH_GRID
        );
        md.push_str(&format!(
            "Each cell: the mean over the {} training seeds ± their sd (how far a result moves when only the seed changes: initialisation and batch order), then in brackets the 95 % percentile-bootstrap interval over the test samples ({} resamples of the test samples with replacement, from a fixed seed; each resample scores the mean of each sample's error averaged over the seeds: how far the result would move on another draw of test samples). The baselines train nothing and have no seed: one number and its interval. zeros predicts e = 0 (the neutral face); the mean predicts the mean e of the k variant samples; the nearest neighbour predicts the e of the k sample whose command a is nearest (Euclidean). At k = 0 both take the twin's pretraining samples instead, what an arm has there.\n\n",
            self.seeds,
            super::cell::RESAMPLES
        ));
        let (fm, fs) = mean_sd(&self.floor.test_mse);
        let gap = self.cell(0, 0).cloned().unwrap_or_default();
        let (gm, gs) = mean_sd(&gap.test_mse);
        let sd = fs.max(gs).max(1e-12);
        md.push_str(&format!(
            "| the twin-pretrained model on | expression MSE |\n|---|---|\n| the twin's test samples (in-domain floor) | {} |\n| the variant's test samples (the gap) | {} |\n\nThe gap is {:.1}× the floor, {:.0} sd (the larger of the two) above it.\n\n",
            arm_cell(&self.floor, Targets::Labels),
            arm_cell(&gap, Targets::Labels),
            gm / fm.max(1e-12),
            (gm - fm) / sd
        ));
        md.push_str(&self.k_table(Targets::Labels));
        md.push('\n');
        md.push_str(&self.versus(Targets::Labels));
        md.push_str(&self.arms_table(Targets::Labels));
        md.push_str(&self.spreads());
        md.push_str("\nChosen learning rates (per seed):");
        for (name, cells) in &self.arms {
            for (k, c) in self.ks.iter().zip(cells) {
                if *k > 0 {
                    md.push_str(&format!(
                        " {name} k={k}: {};",
                        c.chosen_lr
                            .iter()
                            .map(|l| format!("{l:e}"))
                            .collect::<Vec<_>>()
                            .join("/")
                    ));
                }
            }
        }
        md.push_str(&format!(
            "\n\nThe identified twin's own in-domain floor (pretrained on it, its test samples): {}.\n\n",
            arm_cell(&self.id_floor, Targets::Labels)
        ));
        md.push_str(&self.exact_section());
        let id = self.id;
        md.push_str(&format!(
            "## Identification (real2sim) from {} variant samples\n\nLandmark error of the twin against the variant, mean over visible landmarks:\n\n| samples | nominal twin | identified twin |\n|---|---|---|\n| fitted ({}) | {} | {} |\n| held out: the variant's test split ({}) | {} | {} |\n\n",
            id.fit_before.samples,
            id.fit_before.samples,
            err(&Some(id.fit_before)),
            err(&Some(id.fit_after)),
            id.heldout_before.map_or(0, |e| e.samples),
            err(&id.heldout_before),
            err(&id.heldout_after),
        ));
        if let (Some(b), Some(a)) = (id.heldout_before, id.heldout_after) {
            md.push_str(&format!(
                "Held-out error cut by **{:.1} % in px**{} (target ≥ 70 %).\n\n",
                100.0 * (1.0 - a.mean_px / b.mean_px),
                match (b.mean_mm, a.mean_mm, b.mean_mm_across_view, a.mean_mm_across_view) {
                    (Some(x), Some(y), Some(u), Some(v)) => format!(
                        " and **{:.1} % in mm** ({:.1} % across the camera's view, what one camera sees)",
                        100.0 * (1.0 - y / x),
                        100.0 * (1.0 - v / u)
                    ),
                    (Some(x), Some(y), _, _) => format!(" and **{:.1} % in mm**", 100.0 * (1.0 - y / x)),
                    _ => String::new(),
                }
            ));
        }
        let before = distance(&self.space.base, self.truth);
        let after = distance(&id.fitted, self.truth);
        md.push_str(&format!(
            "Distance to the variant's true parameters (the variant is a description, so they are known):\n\n| parameter | nominal | identified |\n|---|---|---|\n| pad position, mean over 22 (mm) | {:.2} | {:.2} |\n| pull direction, mean over 22 (°) | {:.1} | {:.1} |\n| silicone membrane stiffness E·t, ratio to true | {:.3} | {:.3} |\n| jaw servo stiffness, ratio to true | {:.3} | {:.3} |\n| soft tissue foundation stiffness E/t, ratio to true | {:.3} | {:.3} |\n| coupler stiffness, ratio to true | {:.3} | {:.3} |\n| camera position (mm) | {:.2} | {:.2} |\n| camera view axis (°) | {:.2} | {:.2} |\n| camera fovy (°) | {:.3} | {:.3} |\n\nidentify fits the skin's in-plane stiffness E·t, the soft tissue's foundation stiffness E/t and the couplers' stiffness, each as one scale. The skin also bends, with a stiffness E·t³, so its thickness alone does change the face; identify does not fit it, nor the face's shape, and a variant that differs in them (`mjcf/variants/pengrui_out_of_family.toml`) is fitted only by moving the parameters identify does fit: compare the distances above.\n",
            before.anchor_offset_mm,
            after.anchor_offset_mm,
            before.pull_deg,
            after.pull_deg,
            before.membrane_ratio,
            after.membrane_ratio,
            before.jaw_kp_ratio,
            after.jaw_kp_ratio,
            before.foundation_ratio,
            after.foundation_ratio,
            before.coupler_ratio,
            after.coupler_ratio,
            before.camera_pos_mm,
            after.camera_pos_mm,
            before.camera_axis_deg,
            after.camera_axis_deg,
            before.fovy_deg,
            after.fovy_deg,
        ));
        md
    }

    pub fn json(&self) -> Result<serde_json::Value> {
        let cell = |c: &Cell| -> Result<serde_json::Value> {
            let mut v = serde_json::to_value(c)?;
            if let Some(o) = v.as_object_mut() {
                let (m, s) = c.mean_sd();
                o.insert("test_mse_mean".into(), serde_json::json!(m));
                o.insert("test_mse_sd".into(), serde_json::json!(s));
                o.insert("test_mse_ci95".into(), serde_json::json!(c.ci95()));
                o.insert(
                    "test_mse_exact_ci95".into(),
                    serde_json::json!(c.ci95_exact()),
                );
            }
            Ok(v)
        };
        let rows = |key: &str, rows: &[(&str, Vec<Cell>)]| -> Result<Vec<serde_json::Value>> {
            rows.iter()
                .map(|(n, cs)| {
                    Ok(serde_json::json!({
                        key: n,
                        "cells": cs.iter().map(cell).collect::<Result<Vec<_>>>()?,
                    }))
                })
                .collect()
        };
        let mut comparisons = Vec::new();
        let mut arm_comparisons = Vec::new();
        for t in [Targets::Labels, Targets::Exact] {
            for (k, arm, baseline, c) in self.comparisons(t) {
                comparisons.push(serde_json::json!({
                    "targets": t.key(), "k": k, "arm": arm, "baseline": baseline,
                    "diff_mean": c.diff, "diff_ci95": c.diff_ci95, "verdict": c.verdict,
                }));
            }
            for (k, first, second, c) in self.arm_pairs(t) {
                arm_comparisons.push(serde_json::json!({
                    "targets": t.key(), "k": k, "first": first, "second": second,
                    "diff_mean": c.diff, "diff_ci95": c.diff_ci95,
                    "lower": match c.verdict {
                        Verdict::ArmBetter => "first",
                        Verdict::Tie => "tie",
                        Verdict::BaselineBetter => "second",
                    },
                }));
            }
        }
        Ok(serde_json::json!({
            "variant": self.variant_name,
            "landmarks": self.landmarks,
            "variant_look": self.variant_look,
            "seeds": self.seeds,
            "ks": self.ks,
            "bootstrap": {
                "resamples": super::cell::RESAMPLES,
                "seed": super::cell::BOOTSTRAP_SEED,
                "level": 0.95,
                "statistic": "the mean over resampled test samples of each sample's squared error (mean over e's dimensions) averaged over the seeds",
            },
            "floor_mse": self.floor.test_mse,
            "floor_mse_ci95": self.floor.ci95(),
            "identified_twin_floor_mse": self.id_floor.test_mse,
            "identified_twin_floor_mse_ci95": self.id_floor.ci95(),
            "arms": rows("arm", &self.arms)?,
            "baselines": rows("baseline", &self.baselines)?,
            "exact_targets": self.exact_test.map(|n| {
                let (l, offset) = self.label_noise.clone().unwrap_or_default();
                serde_json::json!({
                    "test_samples": n,
                    "label_noise_mse": l.iter().sum::<f64>() / l.len().max(1) as f64,
                    "label_noise_ci95": interval(&l),
                    "label_noise_shared_offset_mse": offset,
                })
            }),
            "comparisons": comparisons,
            "arm_comparisons": arm_comparisons,
            "identify": {
                "fit_before": self.id.fit_before, "fit_after": self.id.fit_after,
                "heldout_before": self.id.heldout_before, "heldout_after": self.id.heldout_after,
                "cost_px2": self.id.fit_cost_px2,
                "distance_before": distance(&self.space.base, self.truth),
                "distance_after": distance(&self.id.fitted, self.truth),
            }
        }))
    }

    pub fn plot(&self) -> Result<facetwin_sim::RgbImage> {
        let cats: Vec<String> = self.ks.iter().map(|k| format!("k = {k}")).collect();
        let point = |i: usize, c: &Cell| {
            if c.is_empty() {
                return Point::new(i as f64, f64::NAN);
            }
            let m = c.mean_sd().0;
            match c.ci95() {
                Some([lo, hi]) => Point::with_spread(i as f64, m, lo, hi),
                None => Point::new(i as f64, m),
            }
        };
        // The zeros baseline stays in the table: on the plot's scale it would flatten the rest.
        let mut series: Vec<Series> = self
            .arms
            .iter()
            .chain(
                self.baselines
                    .iter()
                    .filter(|b| b.0 != super::baselines::Baseline::Zeros.name()),
            )
            .map(|(name, cells)| Series {
                label: (*name).to_string(),
                points: cells.iter().enumerate().map(|(i, c)| point(i, c)).collect(),
                colour: None,
            })
            .collect();
        series.push(Series {
            label: "floor: twin model on twin test data".into(),
            points: (0..self.ks.len()).map(|i| point(i, &self.floor)).collect(),
            colour: None,
        });
        line_chart(&LineChart::new(
            &format!(
                "Sim-to-real: ETM-INV on the variant's test samples ({} seeds, 95 % CI)",
                self.seeds
            ),
            "variant (\"real\") training samples k",
            "expression MSE",
            XAxis::Categories(cats),
            series,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Errors around `level`, the same spread for every caller.
    fn errors(level: f64) -> Vec<f64> {
        (0..200)
            .map(|i| level + 0.01 * ((i * 37 % 101) as f64 / 101.0 - 0.5))
            .collect()
    }

    #[test]
    fn a_baseline_that_is_lower_beats_the_arm_an_equal_one_ties() {
        let arm = vec![errors(0.10), errors(0.12)];
        // The arm's seed mean is 0.11 per sample.
        let lower = compare(&arm, &[errors(0.05)]).unwrap();
        assert_eq!(lower.verdict, Verdict::BaselineBetter);
        assert!((lower.diff - 0.06).abs() < 1e-9, "{}", lower.diff);
        assert!(lower.diff_ci95[0] > 0.0);
        let equal = compare(&[errors(0.11)], &[errors(0.11)]).unwrap();
        assert_eq!(equal.verdict, Verdict::Tie);
        assert!(equal.diff_ci95[0] <= 0.0 && equal.diff_ci95[1] >= 0.0);
        let higher = compare(&arm, &[errors(0.30)]).unwrap();
        assert_eq!(higher.verdict, Verdict::ArmBetter);
        // A tie of noisy errors: the same mean, but the per-sample errors differ.
        let noisy: Vec<f64> = errors(0.11)
            .iter()
            .enumerate()
            .map(|(i, x)| x + if i % 2 == 0 { 0.02 } else { -0.02 })
            .collect();
        assert_eq!(compare(&arm, &[noisy]).unwrap().verdict, Verdict::Tie);
        // Nothing to compare: no verdict.
        assert!(compare(&[], &[errors(0.1)]).is_none());
        assert!(compare(&arm, &[vec![0.1; 3]]).is_none());
    }
}
