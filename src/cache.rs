//! The cache folder of generated twin models (`FACETWIN_CACHE`, or `~/.cache/facetwin/models`),
//! shared by every command that loads the twin.

use std::path::PathBuf;

/// Where generated models are kept, indexed by description.
pub fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FACETWIN_CACHE") {
        return PathBuf::from(d);
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    home.join(".cache").join("facetwin").join("models")
}
