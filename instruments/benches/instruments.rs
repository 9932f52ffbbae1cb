//! Speed of the instruments, per image, on the calling thread (run it on one core:
//! `taskset -c 0 cargo bench -p facetwin-instruments`). Prints median milliseconds.

use std::time::Instant;

use facetwin_instruments::judge::fer_crop;
use facetwin_instruments::{Detector, Gray, Judge, RgbView};

fn photo(name: &str) -> (u32, u32, Vec<u8>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    let bytes = std::fs::read(&path).expect("test photograph");
    let opts = zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(std::io::Cursor::new(bytes), opts);
    let px = dec.decode().expect("decodes");
    let (w, h) = dec.dimensions().expect("dimensions");
    (w as u32, h as u32, px)
}

/// A `side × side` window of an RGB image, from `(x0, y0)`.
fn window(w: u32, px: &[u8], x0: u32, y0: u32, side: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity((side * side * 3) as usize);
    for y in y0..y0 + side {
        let row = ((y * w + x0) * 3) as usize;
        out.extend_from_slice(&px[row..row + (side * 3) as usize]);
    }
    out
}

fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    let det = Detector::open_default().expect("dlib's shape predictor (scripts/setup)");
    let judge = Judge::embedded().expect("embedded weights");
    let (w, h, px) = photo("people-3.jpg");
    let full = RgbView::new(w, h, &px).expect("photo");
    // A 448 px window around one face, the size of the twin's renders in the evaluations.
    let win = window(w, &px, 450, 250, 448);
    let small = RgbView::new(448, 448, &win).expect("window");
    let faces = det.detect(&small);
    assert_eq!(faces.len(), 1, "one face in the window");
    let gray = Gray::from_rgb(&small);
    let b = faces[0].face_box.haar_equivalent_of_dlib();
    let crop = fer_crop(&gray, b).expect("crop");
    println!("instruments, median ms per call on this thread:");
    println!(
        "  detect (HOG + 68 points), 448x448 px, 1 face: {:.1} ms",
        median_ms(21, || {
            std::hint::black_box(det.detect(&small));
        })
    );
    println!(
        "  detect, {w}x{h} px photograph, 3 faces:        {:.1} ms",
        median_ms(5, || {
            std::hint::black_box(det.detect(&full));
        })
    );
    println!(
        "  judge, one 64x64 crop (network only):         {:.2} ms",
        median_ms(101, || {
            std::hint::black_box(judge.judge_crop(&crop));
        })
    );
    println!(
        "  judge, fer's crop + network:                  {:.2} ms",
        median_ms(101, || {
            std::hint::black_box(judge.judge(&gray, b).expect("judge"));
        })
    );
    println!(
        "  judge, mean of 9 shifted crops:               {:.2} ms",
        median_ms(21, || {
            std::hint::black_box(judge.judge_jittered(&gray, b, 8).expect("judge"));
        })
    );
}
