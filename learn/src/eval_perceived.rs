//! `facetwin eval perceived`: each facial actuator at full command as dlib's landmark detector sees
//! it (facetwin-judging::perceived), written as JSON, a Markdown table and a picture.

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_judging::perceived::{PerceivedOptions, PerceivedReport, evaluate};
use facetwin_sim::FaceSim;
use plotters::style::RGBColor;

use crate::plot::{CaptionedItem, captioned_sheet, save_png};

/// Side of each picture cell, px.
const CELL_PX: u32 = 224;

/// Evaluates and writes `eval_perceived.{json,md,png}` into `out` (also `experiment paper`'s stage).
pub fn run(sim: &mut FaceSim, opts: &PerceivedOptions, out: &Path) -> Result<PerceivedReport> {
    let detector = crate::detect::open_detector(0)?;
    let bar = indicatif::ProgressBar::new(1 + 5 + 23);
    let (report, looks) = evaluate(sim, &detector, opts, |what| {
        bar.set_message(what.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    write(out, &report, &looks)?;
    println!("{}", summary(&report));
    println!("wrote {}", out.display());
    Ok(report)
}

pub fn summary(r: &PerceivedReport) -> String {
    format!(
        "perceived by dlib's detector (region motion ≥ {}× its floor): {} of {} facial actuators",
        r.options.threshold, r.perceived, r.facial
    )
}

/// The Markdown table of a report.
pub fn table(r: &PerceivedReport) -> String {
    let mut s = format!(
        "{}.\n\nRender {} px{}, inter-ocular distance (IOD) {:.1} px at neutral. Floor changes (largest landmark motion, IOD): {}.\n\n",
        summary(r),
        r.options.size_px,
        match r.options.box_shift_px {
            0 => String::new(),
            s => format!(
                "; each reading the mean of the detector's points over its box shifted by -{s}, 0, {s} px (3×3)"
            ),
        },
        r.iod_px,
        r.floor_changes
            .iter()
            .map(|f| format!("{} {:.4}", f.change, f.largest_motion_iod))
            .collect::<Vec<_>>()
            .join(", ")
    );
    s.push_str("| actuator | region | detected motion (IOD) | floor (IOD) | ratio | perceived | skin in plane (mm) | skin peak (mm) | area > 25 % of peak (cm²) |\n|---|---|---|---|---|---|---|---|---|\n");
    for a in &r.actuators {
        s.push_str(&format!(
            "| {} | {} | {:.4} | {:.4} | {:.2} | {} | {:.2} | {:.2} | {:.2} |\n",
            a.actuator,
            a.region,
            a.detected_motion_iod,
            a.floor_iod,
            a.ratio,
            if !a.face_found {
                "face lost"
            } else if a.perceived {
                "yes"
            } else {
                "no"
            },
            a.skin_in_plane_mm,
            a.skin_peak_mm,
            a.moving_area_cm2
        ));
    }
    s
}

fn write(
    out: &Path,
    r: &PerceivedReport,
    looks: &facetwin_judging::perceived::PerceivedLooks,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let json = serde_json::to_string_pretty(r)? + "\n";
    std::fs::write(out.join("eval_perceived.json"), json)
        .context("cannot write eval_perceived.json")?;
    std::fs::write(out.join("eval_perceived.md"), table(r))
        .context("cannot write eval_perceived.md")?;
    let scale = f64::from(CELL_PX) / f64::from(r.options.size_px);
    let neutral_pts = looks
        .neutral
        .face
        .as_ref()
        .map(|f| f.points_px.clone())
        .unwrap_or_default();
    let dots = |pts: &[[f64; 2]], c: RGBColor| -> Vec<([f64; 2], RGBColor)> {
        pts.iter()
            .map(|p| ([p[0] * scale, p[1] * scale], c))
            .collect()
    };
    let mut items = vec![CaptionedItem {
        image: crate::image::resize(&looks.neutral.image, CELL_PX),
        dots: dots(&neutral_pts, RGBColor(230, 40, 40)),
        caption: vec!["neutral".into(), "detected landmarks".into()],
    }];
    for (a, l) in r.actuators.iter().zip(&looks.actuators) {
        let mut d = dots(&neutral_pts, RGBColor(230, 40, 40));
        if let Some(f) = &l.face {
            d.extend(dots(&f.points_px, RGBColor(40, 220, 60)));
        }
        items.push(CaptionedItem {
            image: crate::image::resize(&l.image, CELL_PX),
            dots: d,
            caption: vec![
                a.actuator.clone(),
                format!(
                    "{:.1}x floor{}, skin {:.1} mm",
                    a.ratio,
                    if a.perceived { " ✓" } else { "" },
                    a.skin_in_plane_mm
                ),
            ],
        });
    }
    save_png(
        &captioned_sheet(&items, 6)?,
        &out.join("eval_perceived.png"),
    )
}
