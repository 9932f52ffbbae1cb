//! Prints the face's proportions against adult anthropometric norms as the Markdown table of
//! `mjcf/README.md` ("Face proportions"):
//! `cargo run -p facetwin-mjcf --example anthropometry -- [DESCRIPTION.toml]`.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let desc = match std::env::args().nth(1) {
        Some(p) => facetwin_mjcf::Description::from_file(&PathBuf::from(p))?,
        None => facetwin_mjcf::Description::embedded(),
    };
    println!("| measure | Farkas pair | target, male (female) mm | model mm | deviation |");
    println!("|---|---|---|---|---|");
    for m in facetwin_mjcf::landmarks::anthropometry(&desc.face) {
        println!(
            "| {} | {} | {:.0} ({:.0}) | {:.1} | {:+.1} % |",
            m.name,
            m.pair,
            m.target_male_mm,
            m.target_female_mm,
            m.model_mm,
            100.0 * m.deviation()
        );
    }
    Ok(())
}
