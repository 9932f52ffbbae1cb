//! Guards that the checked-in model under `mjcf/generated/` is what its description generates.

use facetwin_mjcf::{Description, generate};

#[test]
fn checked_in_model_matches_its_description() {
    let root = manifest_dir();
    let root = root.as_path();
    let desc = Description::from_file(&root.join("pengrui.toml")).expect("description parses");
    let model = generate(&desc).expect("generates");
    for f in &model.files {
        let path = root.join("generated").join(&f.name);
        let on_disk = std::fs::read(&path).unwrap_or_default();
        assert!(
            on_disk == f.bytes,
            "{} is out of date with mjcf/pengrui.toml: run `facetwin model build`",
            path.display()
        );
    }
}

#[test]
fn generation_is_deterministic() {
    let d = Description::embedded();
    let a = generate(&d).unwrap();
    let b = generate(&d).unwrap();
    assert_eq!(a.model_hash, b.model_hash);
    assert!(a.render_vertices >= 2000);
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
