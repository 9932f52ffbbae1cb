//! `experiment sim2real`'s set-up: its splits never let a test sample train or select anything,
//! and its default "real" robot is really asymmetric in the MJCF the twin loads.

use std::collections::BTreeMap;
use std::path::Path;

use facetwin_mjcf::Description;
use facetwin_models::split::Split;

use facetwin_learn::experiment::arms;

fn pairs(n: u64) -> arms::Pairs {
    arms::Pairs {
        index: (0..n).collect(),
        a: (0..n).map(|i| vec![i as f32]).collect(),
        e: (0..n).map(|i| vec![i as f32]).collect(),
    }
}

#[test]
fn test_samples_never_train_or_validate_and_validation_is_carved_from_the_k() {
    let var = pairs(1500);
    let test: Vec<u64> = var.select(&var.positions(Split::Test)).index;
    let pool = var.pool();
    assert!(test.len() > 250, "{} test samples", test.len());
    for k in [50usize, 200, 1000] {
        let kp = var.select(&pool[..k]);
        let (tr, val) = arms::carve_validation(&kp);
        let tr: Vec<u64> = tr.iter().map(|&p| kp.index[p]).collect();
        let val: Vec<u64> = val.iter().map(|&p| kp.index[p]).collect();
        assert!(
            val.len() >= arms::MIN_VALIDATION,
            "k = {k}: {} validation samples",
            val.len()
        );
        assert_eq!(
            tr.len() + val.len(),
            k,
            "k = {k}: every one of the k samples is used once"
        );
        for v in &val {
            assert!(
                !tr.contains(v),
                "k = {k}: sample {v} both trains and validates"
            );
        }
        for t in &test {
            assert!(
                !tr.contains(t) && !val.contains(t),
                "k = {k}: test sample {t} is among the k"
            );
        }
    }
    // Nested: the 50 samples identify sees are inside every larger k.
    let k50: Vec<u64> = var.select(&pool[..50]).index;
    let k200: Vec<u64> = var.select(&pool[..200]).index;
    assert!(k50.iter().all(|i| k200.contains(i)));
}

/// `(pad position, pull axis)` of every linkage in an MJCF, by actuator name.
fn linkages(xml: &str) -> BTreeMap<String, ([f64; 3], [f64; 3])> {
    let attr = |line: &str, key: &str| -> Option<[f64; 3]> {
        let s = line.split(&format!("{key}=\"")).nth(1)?.split('"').next()?;
        let v: Vec<f64> = s
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        (v.len() == 3).then(|| [v[0], v[1], v[2]])
    };
    let mut out = BTreeMap::new();
    let lines: Vec<&str> = xml.lines().collect();
    for (i, l) in lines.iter().enumerate() {
        let Some(name) = l
            .split("<body name=\"link_")
            .nth(1)
            .and_then(|s| s.split('"').next())
        else {
            continue;
        };
        let pos = attr(l, "pos").unwrap();
        let axis = lines[i + 1..]
            .iter()
            .find(|j| j.contains(&format!("<joint name=\"{name}\"")))
            .and_then(|j| attr(j, "axis"))
            .unwrap();
        out.insert(name.to_string(), (pos, axis));
    }
    out
}

/// Worst mismatch between each `_l` linkage and its mirrored `_r` partner: (mm, degrees), and
/// the number of pairs.
fn mirror_mismatch(xml: &str) -> (Vec<f64>, Vec<f64>) {
    let l = linkages(xml);
    let (mut dpos, mut dang) = (Vec::new(), Vec::new());
    for (name, (p, a)) in &l {
        let Some(stem) = name.strip_suffix("_l") else {
            continue;
        };
        let (q, b) = l[&format!("{stem}_r")];
        let m = [p[0] - q[0], p[1] + q[1], p[2] - q[2]];
        dpos.push((m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt() * 1e3);
        let n = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let c = (a[0] * b[0] - a[1] * b[1] + a[2] * b[2]) / (n(*a) * n(b));
        dang.push(c.clamp(-1.0, 1.0).acos().to_degrees());
    }
    (dpos, dang)
}

#[test]
fn the_default_variant_is_asymmetric_in_the_generated_mjcf() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../mjcf/variants/pengrui_real.toml");
    let variant = Description::from_file(&path).unwrap();
    assert!(!variant.is_mirror_symmetric());
    let nominal = Description::embedded();
    // Negative control: the nominal face's linkages are mirror images.
    let (p0, a0) = mirror_mismatch(facetwin_mjcf::generate(&nominal).unwrap().xml());
    assert_eq!(p0.len(), 9, "nine left/right linkage pairs");
    assert!(
        p0.iter().all(|d| *d < 1e-3) && a0.iter().all(|d| *d < 1e-3),
        "{p0:?} {a0:?}"
    );
    // The variant: every pair's pull axes differ (each side tilted 8-12 deg on its own), and the
    // pads of all but the lip-slit ones (lip_pucker: its pad grips the slit's corner vertex
    // whatever its offset) lie apart from their mirror image.
    let (p, a) = mirror_mismatch(facetwin_mjcf::generate(&variant).unwrap().xml());
    assert_eq!(p.len(), 9);
    assert!(
        p.iter().filter(|d| **d > 0.3).count() >= 8,
        "pads apart (mm): {p:?}"
    );
    for (k, (dp, da)) in p.iter().zip(&a).enumerate() {
        assert!(
            *da > 3.0,
            "pair {k}: {dp:.2} mm, {da:.1} deg apart from the mirror image"
        );
    }
    // And the rest of what the variant documents is in the description it generates from.
    assert!((variant.silicone.young_pa / nominal.silicone.young_pa - 1.5).abs() < 1e-9);
    assert!(variant.silicone.thickness_m != nominal.silicone.thickness_m);
    assert!(variant.sim.jaw_kp != nominal.sim.jaw_kp);
    let d: f64 = (0..3)
        .map(|i| (variant.camera.pos_m[i] - nominal.camera.pos_m[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!((d - 0.01).abs() < 1e-4, "camera {d} m off");
}
