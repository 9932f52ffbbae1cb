//! What `experiment sim2real` writes: the markdown table (the README's), the JSON with every
//! seed's number and chosen learning rate, the figure, and the identification's recovery of the
//! variant's parameters (known here, because the "real" robot is a description).

use crate::error::Result;
use facetwin_mjcf::Description;

use super::cell::{Cell, mean_sd};
use crate::plot::{LineChart, Point, Series, XAxis, line_chart};
use facetwin_collect::identify::params::{CameraPose, Space, angle_between};
use facetwin_collect::identify::{Identified, LandmarkError};

pub struct Report<'a> {
    pub variant_name: String,
    /// How the variant's samples are labelled (its exact landmarks or the detector's).
    pub landmarks: facetwin_collect::identify::detector_space::LandmarkSpace,
    /// What the variant's frames vary in (`generate --randomise` kinds; empty: plain renders).
    pub variant_look: Vec<String>,
    pub nominal_train: usize,
    pub nominal_test: usize,
    pub variant_test: usize,
    pub ks: Vec<usize>,
    pub seeds: u64,
    pub floor: Vec<f64>,
    pub id_floor: Vec<f64>,
    pub arms: Vec<(&'a str, Vec<Cell>)>,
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

    pub fn markdown(&self) -> String {
        let mut md = format!(
            "# Sim-to-real: ETM-INV expression MSE, mean ± sd over {} seeds\n\n\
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
                    ", labelled as a real collection would be: the 68-point detector on its frames, for identify (the twin's renders detected alike) and for the fine-tuning and test targets; the twin's pretraining data keeps its exact landmarks",
            },
            self.nominal_train,
            self.nominal_test,
            self.variant_test,
            super::arms::FINETUNE_GRID,
            super::arms::SCRATCH_GRID
        );
        let (fm, fs) = mean_sd(&self.floor);
        let gap = self
            .cell(0, 0)
            .map(|c| c.test_mse.clone())
            .unwrap_or_default();
        let (gm, gs) = mean_sd(&gap);
        let sd = fs.max(gs).max(1e-12);
        md.push_str(&format!(
            "| the twin-pretrained model on | expression MSE |\n|---|---|\n| the twin's test samples (in-domain floor) | {} |\n| the variant's test samples (the gap) | {} |\n\nThe gap is {:.1}× the floor, {:.0} sd (the larger of the two) above it.\n\n",
            ms(&self.floor),
            ms(&gap),
            gm / fm.max(1e-12),
            (gm - fm) / sd
        ));
        md.push_str("| k variant samples |");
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
            for (k, c) in self.ks.iter().zip(cells) {
                if *k == 0 && c.test_mse.is_empty() {
                    md.push_str(" – |");
                } else {
                    md.push_str(&format!(" {} |", ms(&c.test_mse)));
                }
            }
            md.push('\n');
        }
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
            ms(&self.id_floor)
        ));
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

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "variant": self.variant_name,
            "landmarks": self.landmarks,
            "variant_look": self.variant_look,
            "seeds": self.seeds,
            "ks": self.ks,
            "floor_mse": self.floor,
            "identified_twin_floor_mse": self.id_floor,
            "arms": self.arms.iter().map(|(n, c)| serde_json::json!({"arm": n, "cells": c})).collect::<Vec<_>>(),
            "identify": {
                "fit_before": self.id.fit_before, "fit_after": self.id.fit_after,
                "heldout_before": self.id.heldout_before, "heldout_after": self.id.heldout_after,
                "cost_px2": self.id.fit_cost_px2,
                "distance_before": distance(&self.space.base, self.truth),
                "distance_after": distance(&self.id.fitted, self.truth),
            }
        })
    }

    pub fn plot(&self) -> Result<facetwin_sim::RgbImage> {
        let cats: Vec<String> = self.ks.iter().map(|k| format!("k = {k}")).collect();
        let mut series: Vec<Series> = self
            .arms
            .iter()
            .map(|(name, cells)| Series {
                label: (*name).to_string(),
                points: cells
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        if c.test_mse.is_empty() {
                            Point::new(i as f64, f64::NAN)
                        } else {
                            let (m, s) = mean_sd(&c.test_mse);
                            Point::with_spread(i as f64, m, m - s, m + s)
                        }
                    })
                    .collect(),
                colour: None,
            })
            .collect();
        let (fm, fs) = mean_sd(&self.floor);
        series.push(Series {
            label: "floor: twin model on twin test data".into(),
            points: (0..self.ks.len())
                .map(|i| Point::with_spread(i as f64, fm, fm - fs, fm + fs))
                .collect(),
            colour: None,
        });
        line_chart(&LineChart::new(
            &format!(
                "Sim-to-real: ETM-INV on the variant's test samples (mean ± sd, {} seeds)",
                self.seeds
            ),
            "variant (\"real\") training samples k",
            "expression MSE",
            XAxis::Categories(cats),
            series,
        ))
    }
}
