//! Guards that the checked-in model under `mjcf/generated/` is what its description generates.

use std::path::Path;

use facetwin_mjcf::{Description, generate};

#[test]
fn checked_in_model_matches_its_description() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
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
