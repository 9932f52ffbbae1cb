//! The cache folder of generated twin models, shared by every command that loads the twin.

use std::path::PathBuf;

/// Where generated models are kept, indexed by description ([`facetwin_sim::default_cache_dir`]).
pub fn cache_dir() -> PathBuf {
    facetwin_sim::default_cache_dir()
}
