//! Where the default models (an EDM and an ETM with its ETM-INV, as `experiment paper` writes
//! them into `models/default/`) are found, at run time, so that an installed binary finds them
//! as well as one run from the source tree.
//!
//! Looked for in this order, the first folder that holds both `edm/` and `etm/` wins:
//! 1. `$FACETWIN_MODELS` (the folder itself; set but wrong is an error, not a fallback);
//! 2. next to the binary: `<exe dir>/models/default`, then `<exe dir>/../share/facetwin/models/default`;
//! 3. the cache: `$XDG_CACHE_HOME/facetwin/default-models` (or `~/.cache/facetwin/default-models`);
//! 4. the source tree the binary was built from, if it is still there.
//!
//! Where none holds them, the error names every place it looked.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

/// The environment variable naming the default models' folder.
pub const ENV: &str = "FACETWIN_MODELS";

/// The folder that holds the default `edm/` and `etm/`.
pub fn dir() -> Result<PathBuf> {
    let holds = |d: &Path| d.join("edm").is_dir() && d.join("etm").is_dir();
    if let Some(d) = std::env::var_os(ENV) {
        let d = PathBuf::from(d);
        if holds(&d) {
            return Ok(d);
        }
        bail!(
            "{ENV}={}: no edm/ and etm/ folders there (the layout of models/default/ in the source tree)",
            d.display()
        );
    }
    let tried = candidates();
    if let Some(d) = tried.iter().find(|d| holds(d)) {
        return Ok(d.clone());
    }
    bail!(
        "no default models found (looked in {}); give --edm and --etm, or set {ENV} to a folder \
         holding edm/ and etm/ (such as `experiment paper`'s default_models/)",
        tried
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// Where to look after the environment variable, in order.
fn candidates() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        out.push(exe_dir.join("models").join("default"));
        out.push(exe_dir.join("../share/facetwin/models/default"));
    }
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")));
    if let Some(c) = cache {
        out.push(c.join("facetwin").join("default-models"));
    }
    out.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join("default"),
    );
    out
}

/// The EDM and ETM a command uses: the ones given, or the default ones.
#[derive(clap::Args, Clone, Debug)]
pub struct ModelsArg {
    /// The EDM (default: `edm/` of the default models, trained by `experiment paper`: found in
    /// $FACETWIN_MODELS, next to the binary, in the cache or in the source tree).
    #[arg(long)]
    pub edm: Option<PathBuf>,
    /// The ETM, trained on e as that EDM reads the twin (default: `etm/` of the default models).
    #[arg(long)]
    pub etm: Option<PathBuf>,
}

impl ModelsArg {
    /// The EDM and ETM folders; `default_dir` (the run's [`dir`]) is asked only when one is
    /// not given.
    pub fn resolve(
        &self,
        default_dir: impl FnOnce() -> Result<PathBuf>,
    ) -> Result<(PathBuf, PathBuf)> {
        match (&self.edm, &self.etm) {
            (Some(e), Some(t)) => Ok((e.clone(), t.clone())),
            _ => {
                let d = default_dir()?;
                Ok((
                    self.edm.clone().unwrap_or_else(|| d.join("edm")),
                    self.etm.clone().unwrap_or_else(|| d.join("etm")),
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_tree_is_the_last_place_looked_and_the_binary_s_folder_comes_first() {
        let c = candidates();
        assert!(c.last().unwrap().ends_with("models/default"));
        assert!(c.last().unwrap().starts_with(env!("CARGO_MANIFEST_DIR")));
        let exe = std::env::current_exe().unwrap();
        assert!(c[0].starts_with(exe.parent().unwrap()));
    }
}
