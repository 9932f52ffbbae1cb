//! The judge computes what the Python `fer` package computes (`scripts/fer_reference.py` made
//! `tests/data/fer_reference.json` from fer 25.10.3's Keras model on the same photographs).

mod common;

use facetwin_instruments::judge::fer_crop;
use facetwin_instruments::{FaceBox, Gray, Judge, RgbView};
use serde::Deserialize;

#[derive(Deserialize)]
struct Reference {
    labels: Vec<String>,
    faces: Vec<Face>,
}

#[derive(Deserialize)]
struct Face {
    photo: String,
    box_xywh: [i64; 4],
    crop64: Vec<u8>,
    probabilities: [f32; 7],
}

fn reference() -> Reference {
    let text = std::fs::read_to_string(common::data("fer_reference.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn max_diff(a: &[f32; 7], b: &[f32; 7]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn labels_are_in_the_packages_order() {
    let r = reference();
    assert_eq!(r.labels, facetwin_instruments::EXPRESSIONS);
}

#[test]
fn the_net_gives_the_packages_probabilities_on_its_crops() {
    let judge = Judge::embedded().unwrap();
    let r = reference();
    assert!(r.faces.len() >= 4);
    for f in &r.faces {
        let crop: [u8; 4096] = f.crop64.as_slice().try_into().unwrap();
        let got = judge.judge_crop(&crop).probabilities;
        let d = max_diff(&got, &f.probabilities);
        assert!(
            d < 1e-3,
            "{} {:?}: {got:?} vs {:?}",
            f.photo,
            f.box_xywh,
            f.probabilities
        );
    }
}

#[test]
fn the_crop_of_a_box_is_the_packages_crop() {
    let judge = Judge::embedded().unwrap();
    let r = reference();
    let mut last = String::new();
    let mut gray = None;
    for f in &r.faces {
        if f.photo != last {
            let (w, h, px) = common::photo(&f.photo);
            gray = Some(Gray::from_rgb(&RgbView::new(w, h, &px).unwrap()));
            last = f.photo.clone();
        }
        let g = gray.as_ref().unwrap();
        let [x, y, width, height] = f.box_xywh;
        let b = FaceBox {
            x,
            y,
            width,
            height,
        };
        let crop = fer_crop(g, b).unwrap();
        // JPEG decoders may differ by a grey level here and there (zune-jpeg vs libjpeg-turbo).
        let off: Vec<i32> = crop
            .iter()
            .zip(&f.crop64)
            .map(|(&a, &b)| i32::from(a) - i32::from(b))
            .collect();
        let worst = off.iter().map(|d| d.abs()).max().unwrap();
        let mean = off.iter().map(|d| d.abs()).sum::<i32>() as f64 / off.len() as f64;
        assert!(
            worst <= 2 && mean < 0.2,
            "{} {b:?}: worst {worst}, mean {mean}",
            f.photo
        );
        let got = judge.judge(g, b).unwrap().probabilities;
        assert!(
            max_diff(&got, &f.probabilities) < 5e-3,
            "{} {b:?}: {got:?} vs {:?}",
            f.photo,
            f.probabilities
        );
    }
}
