//! Table III as the user reads it: `table3.md` (the table, the λ ablation and a plain verdict
//! that names the winner, whoever it is), `table3.json` (every figure with its interval) and
//! `closed_loop.png` (target faces beside the ETM's).

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_models::metrics::{MeanCi, bootstrap_mean_ci, row_mse_f32};

use super::baselines::{Kind, Method};

/// Bootstrap resamples of every interval.
const RESAMPLES: usize = 2000;

/// One row's figures.
#[derive(serde::Serialize)]
pub struct Row {
    pub method: String,
    pub kind: Kind,
    pub command_mse: MeanCi,
    pub command_mae: f64,
    pub closed_loop_expression_mse: MeanCi,
}

/// What the table is about (its header).
pub struct Header<'a> {
    pub dataset: &'a str,
    pub target: &'a str,
    pub train: usize,
    pub validation: usize,
    pub test: usize,
    pub closed_loop: usize,
    /// (λ, validation command MSE) of the sweep.
    pub sweep: &'a [(f64, f64)],
}

fn mae(p: &[Vec<f32>], t: &[Vec<f32>]) -> f64 {
    facetwin_models::metrics::mse_mae_f32(p, t).1
}

/// The rows: command errors on every test sample, closed-loop errors on the first `k`.
pub fn rows(methods: &[Method], test_a: &[Vec<f32>], closed: &[Vec<f64>]) -> Vec<Row> {
    methods
        .iter()
        .zip(closed)
        .enumerate()
        .map(|(i, (m, cl))| Row {
            method: m.name.clone(),
            kind: m.kind,
            command_mse: bootstrap_mean_ci(&row_mse_f32(&m.commands, test_a), RESAMPLES, i as u64),
            command_mae: mae(&m.commands, test_a),
            closed_loop_expression_mse: bootstrap_mean_ci(cl, RESAMPLES, 100 + i as u64),
        })
        .collect()
}

/// The verdict: our ETM against the best baseline in closed loop, by a paired bootstrap of the
/// per-sample differences (a tie when the interval holds 0).
pub fn verdict(methods: &[Method], closed: &[Vec<f64>]) -> String {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let Some(ours) = methods.iter().position(|m| m.kind == Kind::Ours) else {
        return String::new();
    };
    let best = methods
        .iter()
        .enumerate()
        .filter(|(_, m)| m.kind == Kind::Baseline)
        .min_by(|a, b| mean(&closed[a.0]).total_cmp(&mean(&closed[b.0])));
    let Some((b, base)) = best else {
        return String::new();
    };
    let diff: Vec<f64> = closed[ours]
        .iter()
        .zip(&closed[b])
        .map(|(x, y)| x - y)
        .collect();
    let d = bootstrap_mean_ci(&diff, RESAMPLES, 7);
    let word = if d.hi < 0.0 {
        "beats"
    } else if d.lo > 0.0 {
        "loses to"
    } else {
        "ties with"
    };
    format!(
        "In closed loop our ETM **{word}** the best baseline, {} (ETM minus baseline, per sample: {d:.4}, 95 % paired bootstrap over {} samples).",
        base.name, d.n
    )
}

pub fn markdown(cx: &Header, rows: &[Row], verdict: &str, picture: bool) -> String {
    let mut md = format!(
        "# Table III on `{}` (target `{}`)\n\nSplit by sample index (`facetwin_models::split`): {} train, {} validation, {} test pairs. Every model trains on the train split and stops on the validation split; λ is chosen on validation. Command errors on all {} test samples; closed loop (command → settle from rest → {} → e, against the target e) on the first {} of them. Brackets: 95 % bootstrap intervals.\n\n| method | command MSE | command MAE | closed-loop expression MSE |\n|---|---|---|---|\n",
        cx.dataset,
        cx.target,
        cx.train,
        cx.validation,
        cx.test,
        cx.test,
        if cx.target == "edm" {
            "image → EDM"
        } else {
            "landmarks → fit"
        },
        cx.closed_loop
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.4} |\n",
            r.method, r.command_mse, r.command_mae, r.closed_loop_expression_mse
        ));
    }
    md.push_str(&format!("\n{verdict}\n"));
    if !cx.sweep.is_empty() {
        md.push_str("\nλ sweep (`train etm`; L = L_com + λ·L_rec): validation command MSE, the measure λ is chosen by.\n\n| λ | validation command MSE |\n|---|---|\n");
        for (l, v) in cx.sweep {
            md.push_str(&format!("| {l} | {v:.5} |\n"));
        }
    }
    md.push_str("\nNo column scores commands through ETM-INV: the ETM is trained against that critic, so such a column would rank the ETM by its own training loss.\n");
    if picture {
        md.push_str("\n`closed_loop.png`: per row, a test sample's face (left) and the twin's face under the ETM's command for its expression (right).\n");
    }
    md
}

/// Writes `table3.md`, `table3.json` and (when there are faces) `closed_loop.png` into `out`.
pub fn write(
    out: &Path,
    md: &str,
    rows: &[Row],
    pairs: Vec<(facetwin_sim::RgbImage, facetwin_sim::RgbImage)>,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    if !pairs.is_empty() {
        let items: Vec<_> = pairs
            .into_iter()
            .flat_map(|(a, b)| [(a, Vec::new(), Vec::new()), (b, Vec::new(), Vec::new())])
            .collect();
        std::fs::write(
            out.join("closed_loop.png"),
            facetwin_sim::encode_png(&crate::plot::landmark_sheet(&items, 2)?)?,
        )
        .context("cannot write closed_loop.png")?;
    }
    std::fs::write(out.join("table3.md"), md).context("cannot write table3.md")?;
    std::fs::write(out.join("table3.json"), serde_json::to_string_pretty(rows)?)
        .context("cannot write table3.json")
}
