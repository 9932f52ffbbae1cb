//! The two described "real robots" of the sim-to-real experiments. The in-family one differs from
//! the nominal twin only in what `identify` fits. The out-of-family one adds what it does not fit,
//! and keeps the in-family differences, so a fit can recover the one part and not the other.

use facetwin_mjcf::Description;

fn variant(name: &str) -> Description {
    let p = manifest_dir().join("variants").join(name);
    Description::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn the_out_of_family_variant_changes_only_what_identify_does_not_fit() {
    let inf = variant("pengrui_real.toml");
    let out = variant("pengrui_out_of_family.toml");
    // What identify fits is the in-family variant's: pads, pulls, jaw, camera, and E·t.
    assert_eq!(out.anchors, inf.anchors);
    assert_eq!(out.camera, inf.camera);
    assert_eq!(out.sim.jaw_kp, inf.sim.jaw_kp);
    let et = |d: &Description| d.silicone.young_pa * d.silicone.thickness_m;
    assert!((et(&out) / et(&inf) - 1.0).abs() < 1e-5, "E·t changed");
    // What it does not fit differs, each by a margin a landmark can show.
    let ratio = |a: f64, b: f64| a / b;
    assert!(ratio(out.silicone.thickness_m, inf.silicone.thickness_m) > 1.2);
    assert!(ratio(out.tissue.young_pa, inf.tissue.young_pa) > 1.5);
    assert!(ratio(out.tissue.thickness_m, inf.tissue.thickness_m) < 0.9);
    let coupler = |d: &Description| d.sim.coupler_n_per_m.unwrap_or(f64::INFINITY);
    assert!(ratio(coupler(&out), coupler(&inf)) < 0.7);
    assert!(out.mechanics.pad_radius_m < 0.9 * inf.mechanics.pad_radius_m);
    for (a, b, what) in [
        (out.face.cheek_m, inf.face.cheek_m, "cheek"),
        (out.face.lip_m, inf.face.lip_m, "lip"),
        (out.face.brow_ridge_m, inf.face.brow_ridge_m, "brow ridge"),
        (out.face.nose_height_m, inf.face.nose_height_m, "nose"),
    ] {
        assert!((a - b) > 0.0009 && (a - b) < 0.003, "{what}: {b} -> {a}");
    }
    assert_ne!(out.robot_id, inf.robot_id);
    // And it is a robot the generator can build.
    facetwin_mjcf::generate(&out).expect("the out-of-family variant generates");
}

/// This package's folder, read when the test runs: `cargo test` sets `CARGO_MANIFEST_DIR` for the
/// test process. The compile-time `env!` value would name whichever checkout last built the
/// test binary when several checkouts share one target dir (cargo then reuses the binary).
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(
        || std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")),
        std::path::PathBuf::from,
    )
}
