//! `facetwin eval expressions`: the expression presets and a random-command sweep as the FER-2013
//! classifier reads them (facetwin-judging::expressions), written as JSON, a Markdown table and a picture.

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_instruments::{EXPRESSIONS, Judge};
use facetwin_judging::expressions::{
    ExpressionLooks, ExpressionOptions, ExpressionReport, evaluate,
};
use facetwin_sim::FaceSim;

use crate::plot::{CaptionedItem, captioned_sheet, save_png};

const CELL_PX: u32 = 224;

/// Evaluates and writes `eval_expressions.{json,md,png}` into `out` (also `experiment paper`'s stage).
pub fn run(sim: &mut FaceSim, opts: &ExpressionOptions, out: &Path) -> Result<ExpressionReport> {
    let detector = crate::detect::open_detector(0)?;
    let judge = Judge::embedded()?;
    let bar = indicatif::ProgressBar::new(
        (facetwin_mjcf::presets::PRESET_NAMES.len() + opts.sweep) as u64,
    );
    let (report, looks) = evaluate(sim, &detector, &judge, opts, |what| {
        bar.set_message(what.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    write(out, &report, &looks)?;
    print!("{}", table(&report));
    println!("wrote {}", out.display());
    Ok(report)
}

fn probs(p: &[f32; 7]) -> String {
    p.iter()
        .map(|v| format!("{v:.2}"))
        .collect::<Vec<_>>()
        .join(" | ")
}

/// The Markdown tables of a report.
pub fn table(r: &ExpressionReport) -> String {
    let head = EXPRESSIONS.join(" | ");
    let mut s = format!(
        "FER-2013 mini-Xception, mean over 9 crops shifted by up to {} px, {} px renders.\n\n| preset | stands for | {head} | top |\n|---|---|{}---|\n",
        r.options.shift_px,
        r.options.size_px,
        "---|".repeat(7)
    );
    for p in &r.presets {
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            p.name,
            p.expected.as_deref().unwrap_or("–"),
            probs(&p.probabilities),
            p.top
        ));
    }
    s.push_str(&format!(
        "\nSweep: {} random commands (1-{} facial actuators active, seed {}), {} without a detected face. Best probability reached per class:\n\n| class | best p | sweep sample | its command |\n|---|---|---|---|\n",
        r.options.sweep, r.options.sweep_max_active, r.options.seed, r.sweep_without_face
    ));
    for b in &r.best {
        let cmd: Vec<String> = b
            .command
            .iter()
            .map(|(n, v)| format!("{n} {v:.2}"))
            .collect();
        s.push_str(&format!(
            "| {} | {:.3} | {} | {} |\n",
            b.class,
            b.best_probability,
            b.sample,
            cmd.join(", ")
        ));
    }
    s
}

fn write(out: &Path, r: &ExpressionReport, looks: &ExpressionLooks) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let json = serde_json::to_string_pretty(r)? + "\n";
    std::fs::write(out.join("eval_expressions.json"), json)
        .context("cannot write eval_expressions.json")?;
    std::fs::write(out.join("eval_expressions.md"), table(r))
        .context("cannot write eval_expressions.md")?;
    let top2 = |p: &[f32; 7]| -> String {
        let mut idx: Vec<usize> = (0..7).collect();
        idx.sort_by(|&a, &b| p[b].total_cmp(&p[a]));
        format!(
            "{} {:.2}, {} {:.2}",
            EXPRESSIONS[idx[0]], p[idx[0]], EXPRESSIONS[idx[1]], p[idx[1]]
        )
    };
    let mut items = Vec::new();
    for (p, l) in r.presets.iter().zip(&looks.presets) {
        items.push(CaptionedItem {
            image: crate::image::resize(&l.image, CELL_PX),
            dots: Vec::new(),
            caption: vec![
                format!("preset {}", p.name),
                if p.face_found {
                    top2(&p.probabilities)
                } else {
                    "no face found".into()
                },
            ],
        });
    }
    for (b, l) in r.best.iter().zip(looks.best.iter().flatten()) {
        items.push(CaptionedItem {
            image: crate::image::resize(&l.image, CELL_PX),
            dots: Vec::new(),
            caption: vec![
                format!("sweep's best {}", b.class),
                format!("p {:.2} (sample {})", b.best_probability, b.sample),
            ],
        });
    }
    save_png(
        &captioned_sheet(&items, 7)?,
        &out.join("eval_expressions.png"),
    )
}
