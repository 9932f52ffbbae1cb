//! dlib's detector and the judge on photographs of people (`tests/data/people-*.jpg`, from the MIT-licensed
//! npm package `@vladmandic/face-api`'s demo folder; `tests/data/LICENSE-face-api`).

mod common;

use facetwin_instruments::{DetectedFace, Detector, Gray, Judge, RgbView};

fn detect(name: &str) -> (Vec<DetectedFace>, Gray) {
    let (w, h, px) = common::photo(name);
    let rgb = RgbView::new(w, h, &px).unwrap();
    let det = Detector::open_default().expect("scripts/setup installs dlib's shape predictor");
    (det.detect(&rgb), Gray::from_rgb(&rgb))
}

fn mean(pts: &[[f64; 2]]) -> [f64; 2] {
    let n = pts.len() as f64;
    [
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
    ]
}

/// The 68 points lie on the face, in the order of the iBUG scheme.
fn assert_points_on_the_face(f: &DetectedFace, what: &str) {
    let b = f.face_box;
    let (gx, gy) = (b.width as f64 * 0.35, b.height as f64 * 0.35);
    for (i, p) in f.points_px.iter().enumerate() {
        assert!(
            p[0] > b.x as f64 - gx
                && p[0] < (b.x + b.width) as f64 + gx
                && p[1] > b.y as f64 - gy
                && p[1] < (b.y + b.height) as f64 + gy,
            "{what}: point {i} {p:?} off its box {b:?}"
        );
    }
    let p = &f.points_px;
    let right_eye = mean(&p[36..42]); // the subject's right: the image's left
    let left_eye = mean(&p[42..48]);
    let nose_tip = p[33];
    let mouth = mean(&p[48..68]);
    let chin = p[8];
    assert!(right_eye[0] < left_eye[0], "{what}: eyes swapped");
    assert!(
        right_eye[1].max(left_eye[1]) < nose_tip[1],
        "{what}: eyes below the nose"
    );
    assert!(nose_tip[1] < mouth[1], "{what}: nose below the mouth");
    assert!(mouth[1] < chin[1], "{what}: mouth below the chin");
    assert!(
        nose_tip[0] > right_eye[0] && nose_tip[0] < left_eye[0],
        "{what}: nose not between the eyes"
    );
    let eye_dist =
        ((left_eye[0] - right_eye[0]).powi(2) + (left_eye[1] - right_eye[1]).powi(2)).sqrt();
    assert!(
        eye_dist > 0.25 * b.width as f64,
        "{what}: eyes {eye_dist:.1} px apart in a {} px box",
        b.width
    );
}

#[test]
fn three_smiling_faces_are_found_with_68_points_on_each() {
    let (faces, _) = detect("people-3.jpg");
    assert_eq!(faces.len(), 3, "{faces:?}");
    for (k, f) in faces.iter().enumerate() {
        assert_eq!(f.points_px.len(), 68);
        assert_points_on_the_face(f, &format!("people-3 face {k}"));
    }
}

#[test]
fn smiling_faces_read_as_happy() {
    let (faces, gray) = detect("people-3.jpg");
    let judge = Judge::embedded().unwrap();
    for f in &faces {
        let r = judge.judge_detected(&gray, f, 8).unwrap();
        let (top, p) = r.top();
        assert_eq!(top, "happy", "{:?}: {:?}", f.face_box, r.probabilities);
        assert!(p > 0.5, "{:?}: happy only {p}", f.face_box);
    }
}

#[test]
fn dlibs_box_maps_onto_the_box_fers_haar_cascade_draws() {
    // people-3's middle face: dlib (567, 376, 216) and fer's Haar cascade (551, 339, 251)
    // (tests/data/fer_reference.json). The mapped box lies within a few pixels of Haar's.
    let (faces, _) = detect("people-3.jpg");
    let b = faces
        .iter()
        .find(|f| (f.face_box.x - 567).abs() < 8)
        .unwrap()
        .face_box;
    let h = b.haar_equivalent_of_dlib();
    let haar = [551i64, 339, 251, 251];
    for (got, want) in [h.x, h.y, h.width, h.height].iter().zip(haar) {
        assert!((got - want).abs() <= 12, "{h:?} vs Haar {haar:?}");
    }
}

#[test]
fn a_picture_without_a_face_gives_no_face() {
    let (w, h) = (320u32, 240u32);
    let px: Vec<u8> = (0..w * h)
        .flat_map(|i| {
            let (x, y) = (i % w, i / w);
            [(x * 255 / w) as u8, (y * 255 / h) as u8, 128]
        })
        .collect();
    let det = Detector::open_default().unwrap();
    assert!(det.detect(&RgbView::new(w, h, &px).unwrap()).is_empty());
}

#[test]
fn a_missing_model_file_names_the_file_and_the_fix() {
    let e = Detector::open(std::path::Path::new("/nonexistent/sp68.dat"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("/nonexistent/sp68.dat") && e.contains("libdlib-data"),
        "{e}"
    );
}

#[test]
fn pixels_that_do_not_make_the_image_are_refused() {
    let e = RgbView::new(4, 4, &[0; 47]).unwrap_err().to_string();
    assert!(e.contains("48") && e.contains("47"), "{e}");
}

/// The photograph moved right by `dx_px` (0..1), each pixel linearly interpolated from its two
/// neighbours (the last column repeats).
fn shifted_right(w: u32, h: u32, px: &[u8], dx_px: f64) -> Vec<u8> {
    let (w, h) = (w as usize, h as usize);
    let mut out = vec![0u8; px.len()];
    for y in 0..h {
        for x in 0..w {
            let src = if x == 0 { 0 } else { x - 1 };
            for c in 0..3 {
                let a = f64::from(px[(y * w + x) * 3 + c]);
                let b = f64::from(px[(y * w + src) * 3 + c]);
                out[(y * w + x) * 3 + c] = ((1.0 - dx_px) * a + dx_px * b).round() as u8;
            }
        }
    }
    out
}

#[test]
fn shifted_boxes_read_the_same_face_finer_than_whole_pixels() {
    let (w, h, px) = common::photo("people-1.jpg");
    let det = Detector::open_default().expect("scripts/setup installs dlib's shape predictor");
    let rgb = RgbView::new(w, h, &px).unwrap();
    // No shift is the plain detector, to the bit.
    assert_eq!(det.detect_with_box_shifts(&rgb, 0), det.detect(&rgb));
    let one = det.detect(&rgb);
    let fine = det.detect_with_box_shifts(&rgb, 3);
    assert_eq!(one.len(), fine.len());
    for (a, b) in one.iter().zip(&fine) {
        assert_eq!(a.face_box, b.face_box, "the boxes are the detector's own");
        let off = a
            .points_px
            .iter()
            .zip(&b.points_px)
            .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        assert!(
            off < 0.1 * a.face_box.width as f64,
            "a point moved {off:.2} px between the readings"
        );
    }
    let fractional = fine[0]
        .points_px
        .iter()
        .filter(|p| (p[0] - 0.5).fract().abs() > 1e-9)
        .count();
    assert!(
        fractional > 34,
        "{fractional} of 68 points off the pixel grid"
    );
    // The face moved right by 0.4 px: a whole-pixel reading sees each point move 0 or 1 px; the
    // shifted boxes' mean sees it nearer 0.4 px, point by point.
    let moved = shifted_right(w, h, &px, 0.4);
    let rgb_moved = RgbView::new(w, h, &moved).unwrap();
    let err = |before: &[DetectedFace], after: &[DetectedFace]| -> f64 {
        let (p, q) = (&before[0].points_px, &after[0].points_px);
        let e: f64 = p
            .iter()
            .zip(q)
            .map(|(a, b)| (b[0] - a[0] - 0.4).powi(2))
            .sum();
        (e / p.len() as f64).sqrt()
    };
    let e_one = err(&one, &det.detect(&rgb_moved));
    let e_fine = err(&fine, &det.detect_with_box_shifts(&rgb_moved, 3));
    assert!(
        e_fine < 0.8 * e_one,
        "rms error of the 0.4 px motion: shifted boxes {e_fine:.3} px, one box {e_one:.3} px"
    );
}
