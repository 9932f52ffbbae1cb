//! Landmark-fit speed on one core: `cargo run --release -p facetwin-models --example bench_fit`.
//! Random faces of the embedded model (shape ±1, 40 % of the AUs active, head turned up to
//! ±0.15 rad, jaw up to 0.2 rad), projected at 1800 px/m; fitted from 2D, and from 2D + 3D.
use std::time::Instant;

use facetwin_models::fit::project;
use facetwin_models::head::{JOINT_GLOBAL, JOINT_JAW};
use facetwin_models::{FitOptions, Fitter, embedded};
use rand::{Rng, SeedableRng};

fn main() {
    let m = embedded();
    let fitter = Fitter::new(&m);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let opts = FitOptions::default();
    let (mut t2, mut t3, mut it2, mut rms2, mut e3) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..200 {
        let mut p = m.zero_params();
        p.shape
            .iter_mut()
            .for_each(|x| *x = rng.random_range(-1.0..1.0));
        p.expression.iter_mut().for_each(|x| {
            *x = if rng.random_bool(0.4) {
                rng.random_range(0.0..0.8)
            } else {
                0.0
            }
        });
        p.pose.joints_aa_rad[JOINT_GLOBAL] = [
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.15..0.15),
            rng.random_range(-0.15..0.15),
        ];
        p.pose.joints_aa_rad[JOINT_JAW] = [0.0, rng.random_range(0.0..0.2), 0.0];
        let (l3, _) = m.landmarks_3d(&p).unwrap();
        let px: Vec<[f64; 2]> = l3
            .iter()
            .map(|q| project(*q, 1800.0, [112.0, 112.0]))
            .collect();
        let vis = vec![true; 70];
        let t = Instant::now();
        let r = fitter.fit(&px, &vis, None, &opts).unwrap();
        t2.push(t.elapsed().as_secs_f64() * 1e3);
        it2.push(r.iterations as f64);
        rms2.push(r.rms_px);
        let t = Instant::now();
        let r = fitter.fit(&px, &vis, Some(&l3), &opts).unwrap();
        t3.push(t.elapsed().as_secs_f64() * 1e3);
        e3.push(
            r.params
                .expression
                .iter()
                .zip(&p.expression)
                .map(|(a, b)| (a - b).abs())
                .sum::<f64>()
                / p.expression.len() as f64,
        );
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() * 9 / 10])
    };
    let (a, a90) = med(&mut t2);
    let (b, b90) = med(&mut t3);
    println!(
        "model: {} vertices, {} shape, {} expression components; 200 random faces",
        m.vertex_count(),
        m.shape_count(),
        m.expr_count()
    );
    println!(
        "fit from 2D landmarks:      median {a:.2} ms, p90 {a90:.2} ms, median {:.0} iterations, median rms {:.4} px",
        med(&mut it2).0,
        med(&mut rms2).0
    );
    println!(
        "fit from 2D + 3D landmarks: median {b:.2} ms, p90 {b90:.2} ms, median mean |e error| {:.4}",
        med(&mut e3).0
    );
}
