//! The embedded head model and the landmark fit: what users of the model rely on.

use facetwin_mjcf::Description;
use facetwin_mjcf::face::build_meshes;
use facetwin_mjcf::vec3::dist;
use facetwin_models::fit::project;
use facetwin_models::head::{JOINT_GLOBAL, JOINT_JAW};
use facetwin_models::{FitOptions, Fitter, HeadParams, au_index, embedded};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn the_robots_neutral_face_is_the_models_zero() {
    let m = embedded();
    let twin = build_meshes(&Description::embedded().face).render;
    let v = m.vertices(&m.zero_params()).unwrap();
    assert_eq!(v.len(), twin.pos.len());
    assert_eq!(m.faces.len(), twin.tris.len());
    let worst = v
        .iter()
        .zip(&twin.pos)
        .map(|(a, b)| dist(*a, *b))
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
    let (l, has) = m.landmarks_3d(&m.zero_params()).unwrap();
    assert_eq!(l.len(), 70);
    assert!(
        has.iter().all(|h| *h),
        "the embedded model has all 70 landmarks"
    );
    // Pupils sit in front of the eye openings, left one on +y.
    assert!(l[69][1] > 0.02 && l[68][1] < -0.02);
}

#[test]
fn shape_basis_is_orthonormal_at_two_millimetres_rms() {
    let m = embedded();
    let n = m.vertex_count() as f64;
    let s = &m.shape_dirs;
    for i in 0..s.ncols() {
        let rms = (s.column(i).norm_squared() / n).sqrt();
        assert!((rms - 0.002).abs() < 1e-9, "component {i}: {rms}");
        for j in 0..i {
            let c = s.column(i).dot(&s.column(j)) / (s.column(i).norm() * s.column(j).norm());
            assert!(c.abs() < 1e-9, "components {i} and {j}: cos {c}");
        }
    }
    assert_eq!(m.shape_names[0], "face_width");
}

#[test]
fn action_units_move_the_landmarks_they_name() {
    let m = embedded();
    let zero = m.landmarks_3d(&m.zero_params()).unwrap().0;
    let with = |au: &str, v: f64| {
        let mut p = m.zero_params();
        p.expression[au_index(au).unwrap()] = v;
        m.landmarks_3d(&p).unwrap().0
    };
    // iBUG: 48/54 mouth corners, 19/24 brow middles, 21/22 inner brows, 57 lower lip.
    let au12 = with("AU12", 1.0);
    assert!(
        au12[48][2] - zero[48][2] > 0.002 && au12[54][2] - zero[54][2] > 0.002,
        "AU12 raises the corners"
    );
    assert!(
        (au12[48][2] - zero[48][2] - (au12[54][2] - zero[54][2])).abs() < 1e-6,
        "symmetric"
    );
    let au1 = with("AU1", 1.0);
    assert!(
        au1[21][2] - zero[21][2] > 0.003,
        "AU1 raises the inner brow"
    );
    let au4 = with("AU4", 1.0);
    assert!(
        au4[21][2] < zero[21][2] && au4[21][1].abs() < zero[21][1].abs(),
        "AU4 lowers and gathers the brows"
    );
    // The jaw joint opens the mouth: the lower lip goes down, the upper one stays.
    let mut p = m.zero_params();
    p.pose.joints_aa_rad[JOINT_JAW] = [0.0, 0.2, 0.0];
    let open = m.landmarks_3d(&p).unwrap().0;
    assert!(
        zero[57][2] - open[57][2] > 0.005,
        "lower lip drops {}",
        zero[57][2] - open[57][2]
    );
    assert!((open[51][2] - zero[51][2]).abs() < 1e-4, "upper lip stays");
}

#[test]
fn bad_parameters_are_clear_errors() {
    let m = embedded();
    let mut p = m.zero_params();
    p.shape.pop();
    assert!(m.vertices(&p).unwrap_err().to_string().contains("shape"));
    let mut p = m.zero_params();
    p.expression[0] = f64::NAN;
    assert!(m.vertices(&p).is_err());
}

/// A face's 3D landmarks and their projection by the test camera (1800 px/m, centre 112, 118).
fn camera_landmarks(
    m: &facetwin_models::HeadModel,
    p: &HeadParams,
) -> (Vec<[f64; 3]>, Vec<[f64; 2]>) {
    let (l3, _) = m.landmarks_3d(p).unwrap();
    let px = l3
        .iter()
        .map(|q| project(*q, 1800.0, [112.0, 118.0]))
        .collect();
    (l3, px)
}

fn random_params(rng: &mut ChaCha8Rng, m: &facetwin_models::HeadModel) -> HeadParams {
    let mut p = m.zero_params();
    for x in p.shape.iter_mut() {
        *x = rng.random_range(-1.0..1.0);
    }
    for x in p.expression.iter_mut() {
        *x = if rng.random_bool(0.4) {
            rng.random_range(0.0..0.8)
        } else {
            0.0
        };
    }
    p.pose.joints_aa_rad[JOINT_GLOBAL] = [
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.15..0.15),
    ];
    p.pose.joints_aa_rad[JOINT_JAW] = [0.0, rng.random_range(0.0..0.2), 0.0];
    p
}

#[test]
fn fit_reproduces_noise_free_landmarks_exactly() {
    let m = embedded();
    let fitter = Fitter::new(&m);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let opts = FitOptions {
        lambda_shape: 1e-8,
        lambda_expression: 1e-8,
        lambda_pose: 1e-8,
        ..FitOptions::default()
    };
    for trial in 0..5 {
        let truth = random_params(&mut rng, &m);
        let (l3, px) = camera_landmarks(&m, &truth);
        let vis = vec![true; 70];
        let r = fitter.fit(&px, &vis, None, &opts).unwrap();
        assert!(
            r.rms_px < 0.01,
            "trial {trial}: rms {} px after {} iterations",
            r.rms_px,
            r.iterations
        );
        // With 3D landmarks too, the parameters themselves come back.
        let r3 = fitter.fit(&px, &vis, Some(&l3), &opts).unwrap();
        let (worst, e_err) = r3
            .params
            .expression
            .iter()
            .zip(&truth.expression)
            .map(|(a, b)| (a - b).abs())
            .enumerate()
            .fold((0, 0.0), |acc, (k, x)| if x > acc.1 { (k, x) } else { acc });
        let jaw_err = (r3.params.pose.joints_aa_rad[JOINT_JAW][1]
            - truth.pose.joints_aa_rad[JOINT_JAW][1])
            .abs();
        assert!(
            r3.rms_px < 0.01 && jaw_err < 1e-3,
            "trial {trial}: rms {} jaw err {jaw_err}",
            r3.rms_px
        );
        assert!(
            e_err < 0.02,
            "trial {trial}: worst AU error {e_err} ({})",
            m.expr_names[worst]
        );
        assert!(
            (r.scale_px_per_m - 1800.0).abs() / 1800.0 < 0.02,
            "scale {}",
            r.scale_px_per_m
        );
    }
}

/// Guards the FACS box of the fit: a face pulled beyond what AUs in `[0, 1]` can make (here lip
/// corners stretched to -1.5 of a full AU20 and a smile at 2) must be read inside the box, as the
/// nearest face a human can make, while the unbounded fit still finds the out-of-box parameters
/// (so the bound, not a weak fit, is what keeps them in).
#[test]
fn bounded_fit_keeps_action_units_between_absent_and_maximal() {
    let m = embedded();
    let fitter = Fitter::new(&m);
    let mut truth = m.zero_params();
    truth.expression[au_index("AU20").unwrap()] = -1.5;
    truth.expression[au_index("AU12").unwrap()] = 2.0;
    truth.expression[au_index("AU1").unwrap()] = 0.6;
    let (l3, px) = camera_landmarks(&m, &truth);
    let vis = vec![true; 70];
    let opts = FitOptions {
        lambda_shape: 1e-8,
        lambda_expression: 1e-8,
        lambda_pose: 1e-8,
        ..FitOptions::default()
    };
    let bounded = fitter.fit(&px, &vis, Some(&l3), &opts).unwrap();
    for (k, x) in bounded.params.expression.iter().enumerate() {
        assert!(
            (0.0..=1.0).contains(x),
            "{} = {x} outside [0, 1]",
            m.expr_names[k]
        );
    }
    // In-box AUs are still read: AU1 at 0.6 and the smile at its maximum.
    let au = |r: &facetwin_models::fit::FitResult, name: &str| {
        r.params.expression[au_index(name).unwrap()]
    };
    assert!(
        (au(&bounded, "AU1") - 0.6).abs() < 0.25,
        "AU1 {}",
        au(&bounded, "AU1")
    );
    assert!(au(&bounded, "AU12") > 0.9, "AU12 {}", au(&bounded, "AU12"));
    let free = fitter
        .fit(
            &px,
            &vis,
            Some(&l3),
            &FitOptions {
                expression_bounds: None,
                ..opts
            },
        )
        .unwrap();
    assert!(
        (au(&free, "AU20") + 1.5).abs() < 0.05,
        "unbounded AU20 {}",
        au(&free, "AU20")
    );
    assert!(
        free.rms_px < bounded.rms_px,
        "{} vs {}",
        free.rms_px,
        bounded.rms_px
    );
}

#[test]
fn fit_ignores_hidden_landmarks_and_refuses_too_few() {
    let m = embedded();
    let fitter = Fitter::new(&m);
    let (l3, _) = m.landmarks_3d(&m.zero_params()).unwrap();
    let mut px: Vec<[f64; 2]> = l3
        .iter()
        .map(|p| project(*p, 1500.0, [100.0, 100.0]))
        .collect();
    let mut vis = vec![true; 70];
    for i in 0..17 {
        px[i] = [1e6, -1e6]; // garbage on the jaw line, flagged hidden
        vis[i] = false;
    }
    let r = fitter.fit(&px, &vis, None, &FitOptions::default()).unwrap();
    assert!(r.rms_px < 0.05, "{}", r.rms_px);
    let few = vec![false; 70];
    assert!(
        fitter
            .fit(&px, &few, None, &FitOptions::default())
            .unwrap_err()
            .to_string()
            .contains("usable landmarks")
    );
}

/// A full action unit is the face's maximal movement: the size in `AU_PEAK_LANDMARK_MM` at the
/// landmark it moves most (before the calibration AU43 closed a third of the eye, and most AUs
/// moved the face half as far as a person's face moves).
#[test]
fn full_action_units_move_the_face_by_their_stated_size_and_au43_closes_the_eyes() {
    use facetwin_models::embedded::{AU_PEAK_LANDMARK_MM, lid_opening_m};
    let m = embedded();
    let zero = m.landmarks_3d(&m.zero_params()).unwrap().0;
    let full = |au: &str| {
        let mut p = m.zero_params();
        p.expression[au_index(au).unwrap()] = 1.0;
        m.landmarks_3d(&p).unwrap().0
    };
    for (au, target_mm) in AU_PEAK_LANDMARK_MM {
        let peak_mm = full(au)
            .iter()
            .zip(&zero)
            .map(|(a, b)| dist(*a, *b))
            .fold(0.0, f64::max)
            * 1e3;
        assert!(
            (peak_mm - target_mm).abs() < 0.01 * target_mm,
            "{au}: {peak_mm:.2} mm at full intensity, stated {target_mm} mm"
        );
    }
    let open_mm = lid_opening_m(&zero) * 1e3;
    let closed_mm = lid_opening_m(&full("AU43")) * 1e3;
    assert!(open_mm > 4.0, "neutral lids {open_mm:.2} mm apart");
    assert!(
        closed_mm.abs() < 0.2,
        "AU43 leaves the lids {closed_mm:.2} mm apart"
    );
    // Half an AU43 half closes them (the scale is linear, not clamped).
    let mut half = m.zero_params();
    half.expression[au_index("AU43").unwrap()] = 0.5;
    let half_mm = lid_opening_m(&m.landmarks_3d(&half).unwrap().0) * 1e3;
    assert!(
        (half_mm - open_mm / 2.0).abs() < 0.2,
        "half AU43: {half_mm:.2} mm"
    );
}
