//! iBUG `.pts` files (the 300-W format that common landmark tools read and write): the one reader and
//! writer of the project. Points are pixels in the project's convention (origin at the image's
//! top-left corner, a pixel's centre at `i + 0.5`).

use std::path::Path;

use crate::error::{InstrumentsError, Result};

/// Parses an iBUG `.pts` file of 68 points; `path` names it in errors.
pub fn parse(text: &str, path: &Path) -> Result<Vec<[f64; 2]>> {
    let bad = |what: String| InstrumentsError::Pts {
        path: path.to_path_buf(),
        what,
    };
    let n: usize = text
        .lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("n_points:")
                .map(|v| v.trim().to_string())
        })
        .ok_or_else(|| bad("no `n_points:` line".into()))?
        .parse()
        .map_err(|_| bad("bad n_points".into()))?;
    let body = text
        .split_once('{')
        .and_then(|(_, b)| b.split_once('}'))
        .map(|(b, _)| b)
        .ok_or_else(|| bad("no { ... } block".into()))?;
    let mut pts = Vec::new();
    for l in body.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let v: Vec<f64> = l
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        if v.len() != 2 || !v.iter().all(|x| x.is_finite()) {
            return Err(bad(format!("bad point line `{l}`")));
        }
        pts.push([v[0], v[1]]);
    }
    if pts.len() != n || n != 68 {
        return Err(bad(format!(
            "expected 68 points (n_points {n}), got {}",
            pts.len()
        )));
    }
    Ok(pts)
}

/// The text of a `.pts` file.
pub fn format(points_px: &[[f64; 2]]) -> String {
    let mut s = format!("version: 1\nn_points: {}\n{{\n", points_px.len());
    for p in points_px {
        s.push_str(&format!("{:.3} {:.3}\n", p[0], p[1]));
    }
    s.push_str("}\n");
    s
}

/// Writes a `.pts` file through a temporary name, so a killed run leaves no half file.
pub fn write(path: &Path, points_px: &[[f64; 2]]) -> Result<()> {
    let tmp = path.with_extension("pts.tmp");
    let io = |source| InstrumentsError::Io {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, format(points_px)).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_written_reads_back() {
        let pts: Vec<[f64; 2]> = (0..68).map(|i| [i as f64 + 0.25, 2.0 * i as f64]).collect();
        let back = parse(&format(&pts), Path::new("x.pts")).unwrap();
        assert_eq!(back, pts);
    }

    #[test]
    fn a_short_file_is_refused_with_its_count() {
        let pts: Vec<[f64; 2]> = (0..5).map(|i| [i as f64, 0.0]).collect();
        let e = parse(&format(&pts), Path::new("x.pts"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.pts") && e.contains("got 5"), "{e}");
    }
}
