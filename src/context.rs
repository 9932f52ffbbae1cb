//! What every command runs with: where generated models are cached, where the default models are
//! found, and how a command's `--model`/`--description` becomes a loaded twin.

use std::path::PathBuf;

use anyhow::Result;
use facetwin_mjcf::Description;
use facetwin_sim::FaceSim;

use crate::args::ModelArg;
use crate::default_models;

/// The folders a command reads from and writes to besides its own arguments.
pub struct RunContext {
    /// Where generated models are kept, indexed by description ([`facetwin_sim::default_cache_dir`]).
    pub cache_dir: PathBuf,
}

impl RunContext {
    /// The context of this user and machine.
    pub fn from_env() -> Self {
        Self {
            cache_dir: facetwin_sim::default_cache_dir(),
        }
    }

    /// The folder that holds the default `edm/` and `etm/` ([`default_models::dir`]): looked up
    /// only by the commands that use them, so the others run where none is installed.
    pub fn default_models_dir(&self) -> Result<PathBuf> {
        default_models::dir()
    }

    /// The MJCF file a `--model`/`--description` pair names (generated into the cache if need be).
    pub fn model_xml(&self, arg: &ModelArg) -> Result<PathBuf> {
        Ok(match (&arg.model, &arg.description) {
            (Some(m), _) => m.clone(),
            (None, Some(d)) => {
                facetwin_sim::materialise(&Description::from_file(d)?, &self.cache_dir)?
            }
            (None, None) => facetwin_sim::materialise(&Description::embedded(), &self.cache_dir)?,
        })
    }

    /// The twin a `--model`/`--description` pair names, loaded.
    pub fn load(&self, arg: &ModelArg) -> Result<FaceSim> {
        Ok(FaceSim::load(&self.model_xml(arg)?)?)
    }
}
