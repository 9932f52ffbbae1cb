//! `facetwin judge`: the FER-2013 expression classifier (facetwin-instruments) on the faces dlib
//! finds in pictures: 7 probabilities per face, as a table or JSON.

use std::path::PathBuf;

use anyhow::Result;
use facetwin_instruments::{EXPRESSIONS, Gray, Judge, RgbView};
use serde::Serialize;

use facetwin_learn::detect::{faces_in, open_detector};

#[derive(clap::Args)]
pub struct JudgeCmd {
    /// Pictures (PNG or JPEG).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Mean over the 3×3 grid of crops shifted by this many px (0: the one crop `fer` takes).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(i64).range(0..=64))]
    pub shift_px: i64,
    /// Double the image this many times before detection (small faces).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub upsample: u32,
}

#[derive(Serialize)]
struct FaceOut {
    image: String,
    face: usize,
    box_xywh: [i64; 4],
    probabilities: std::collections::BTreeMap<&'static str, f32>,
    top: &'static str,
}

impl JudgeCmd {
    pub fn run(&self) -> Result<()> {
        let detector = open_detector(self.upsample)?;
        let judge = Judge::embedded()?;
        let mut rows = Vec::new();
        let mut missing = Vec::new();
        for path in &self.images {
            let img = facetwin_learn::image::read(path)?;
            let faces = faces_in(&detector, &img)?;
            if faces.is_empty() {
                eprintln!("{}: no face found", path.display());
                missing.push(path.display().to_string());
            }
            let gray = Gray::from_rgb(&RgbView::new(img.width, img.height, &img.data)?);
            for (k, f) in faces.iter().enumerate() {
                let b = f.face_box.haar_equivalent_of_dlib();
                let r = judge.judge_jittered(&gray, b, self.shift_px)?;
                rows.push(FaceOut {
                    image: path.display().to_string(),
                    face: k,
                    box_xywh: [b.x, b.y, b.width, b.height],
                    probabilities: EXPRESSIONS.iter().copied().zip(r.probabilities).collect(),
                    top: r.top().0,
                });
            }
        }
        if self.json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        } else {
            println!(
                "{:<32} {:>4} {}  top",
                "image",
                "face",
                EXPRESSIONS.map(|e| format!("{e:>8}")).join("")
            );
            for r in &rows {
                let p: String = EXPRESSIONS
                    .iter()
                    .map(|e| format!("{:>8.3}", r.probabilities[e]))
                    .collect();
                println!("{:<32} {:>4} {p}  {}", r.image, r.face, r.top);
            }
        }
        Ok(facetwin_learn::image::all_had_a_face(
            &missing,
            self.images.len(),
        )?)
    }
}
