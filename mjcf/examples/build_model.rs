//! Writes the model of a description into a folder without building the CLI (handy while
//! editing `mjcf/`): `cargo run -p facetwin-mjcf --example build_model -- [DESCRIPTION.toml] [OUT]`.
//! Defaults: the embedded description into `mjcf/generated/`. `facetwin model build` does the same.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let desc = match args.next() {
        Some(p) => facetwin_mjcf::Description::from_file(&PathBuf::from(p))?,
        None => facetwin_mjcf::Description::embedded(),
    };
    let out = PathBuf::from(
        args.next()
            .unwrap_or_else(|| facetwin_mjcf::GENERATED_DIR.into()),
    );
    let model = facetwin_mjcf::generate(&desc)?;
    model.write_to(&out)?;
    println!(
        "{}: {} physics vertices, {} render vertices, hash {}",
        out.display(),
        model.physics_vertices,
        model.render_vertices,
        &model.model_hash[..16]
    );
    Ok(())
}
