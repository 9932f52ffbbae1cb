//! `docs/results.md`: every table of `experiment paper` on one page, in the order a reader asks
//! (what the face shows, the representations, the mapping, human → robot), each section the
//! report its stage wrote, with its headings moved one level down and a link to the files it
//! came from. `experiment paper` writes it into `DIR/docs/` after the reports it gathers, so the
//! page and its sources never disagree; the repository's copy is checked against the committed
//! reports by a test.

use std::path::Path;

use crate::error::{Context, Result};

/// The file name, beside the reports it gathers.
pub const FILE: &str = "results.md";

/// The sections: a heading, the markdown report and the figures shown under it (all in `docs/`).
pub const SECTIONS: [(&str, &str, &[&str]); 6] = [
    (
        "The face, through instruments trained on real people: perceived actuators",
        "eval_perceived.md",
        &["eval_perceived.png"],
    ),
    (
        "The face, through instruments trained on real people: expression presets",
        "eval_expressions.md",
        &["eval_expressions.png"],
    ),
    (
        "Tables I and II: expression representations",
        "eval_representations.md",
        &["tsne_representations.png"],
    ),
    (
        "Table III: the ETM, targets from the landmark fit",
        "table3_etm.md",
        &["closed_loop.png"],
    ),
    (
        "Table III: the ETM, targets from the EDM",
        "table3_etm_edm_target.md",
        &[],
    ),
    (
        "Human → robot imitation",
        "eval_imitation.md",
        &["eval_imitation.png", "imitate_example.png"],
    ),
];

/// The page, from the reports in `docs` (a report that is missing is named as missing).
pub fn render(docs: &Path) -> Result<String> {
    let mut page = String::from(
        "# Results\n\nEvery table of `facetwin experiment paper --out DIR`, as that run wrote it into \
         `DIR/docs/` (this page is written by the same run, from the files linked under each \
         heading). How each was measured, and what it does and does not show: the topic pages \
         linked from the README. Sim-to-real has its own page, [sim-to-real.md](sim-to-real.md), \
         written by `facetwin experiment sim2real`.\n",
    );
    for (title, report, figures) in SECTIONS {
        page.push_str(&format!("\n## {title}\n\nFrom [{report}]({report}).\n\n"));
        let path = docs.join(report);
        if !path.exists() {
            page.push_str("(not in this run)\n");
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        page.push_str(&demote_headings(&text));
        if !page.ends_with('\n') {
            page.push('\n');
        }
        for f in figures.iter().filter(|f| docs.join(f).exists()) {
            page.push_str(&format!("\n![{f}]({f})\n"));
        }
    }
    Ok(page)
}

/// Writes [`render`] into `docs/results.md`.
pub fn write(docs: &Path) -> Result<()> {
    let page = render(docs)?;
    let path = docs.join(FILE);
    std::fs::write(&path, page).with_context(|| format!("cannot write {}", path.display()))
}

/// Every markdown heading one level down (`#` → `###`, under the page's `##` sections).
fn demote_headings(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 64);
    let mut in_code = false;
    for line in text.lines() {
        if line.starts_with("```") {
            in_code = !in_code;
        }
        if !in_code && line.starts_with('#') {
            out.push_str("##");
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_move_down_and_code_blocks_stay() {
        let t = demote_headings("# A\ntext\n## B\n```\n# not a heading\n```\n");
        assert_eq!(t, "### A\ntext\n#### B\n```\n# not a heading\n```\n");
    }

    #[test]
    fn a_missing_report_is_named_and_a_present_one_is_included() {
        let dir = std::env::temp_dir().join(format!("facetwin-results-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("table3_etm.md"), "# Table III\n| a |\n").unwrap();
        let page = render(&dir).unwrap();
        assert!(page.contains("### Table III\n| a |\n"), "{page}");
        assert!(page.contains("(not in this run)"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The repository's page is the one the committed reports give: regenerate it with
    /// `FACETWIN_WRITE_RESULTS=1 cargo test --release --workspace --lib results_page`.
    #[test]
    fn the_repository_s_results_page_matches_its_reports() {
        let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs");
        if std::env::var_os("FACETWIN_WRITE_RESULTS").is_some() {
            write(&docs).unwrap();
        }
        let committed = std::fs::read_to_string(docs.join(FILE)).unwrap();
        assert_eq!(
            committed,
            render(&docs).unwrap(),
            "docs/results.md is stale"
        );
    }
}
