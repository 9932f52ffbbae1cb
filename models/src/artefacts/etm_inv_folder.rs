//! An ETM-INV folder (`facetwin train etm-inv`): `model.safetensors` (see [`crate::etm`]),
//! `config.json` ([`EtmInvConfig`], `"kind": "etm-inv"`) and the CLI's `targets.json` (the
//! pairs it learned from).
//!
//! The config names the EDM whose readings were its targets (`--target edm`): an absolute
//! folder as training records it, or one relative to the ETM-INV's own folder (the checked-in
//! default models, `../edm`); [`EtmInvFolder::read`] resolves it, nobody else does.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::json_file::{self, ModelConfig};
use crate::error::Result;
use crate::etm::{self, Epoch, EtmConfig, FitOptions, Mlp};

/// `kind` of an ETM-INV's `config.json`.
pub const KIND: &str = "etm-inv";
pub use super::json_file::CONFIG_FILE;

/// Where the expressions a model learned from came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// The landmark fit of each sample (`--target fit`).
    Fit,
    /// An EDM's reading of each sample's image (`--target edm`, the paper's way).
    Edm,
}

impl Target {
    /// The name the command line and the files use (`fit`, `edm`).
    pub fn name(self) -> &'static str {
        match self {
            Target::Fit => "fit",
            Target::Edm => "edm",
        }
    }
    /// The target called `name` (`None` for any other name).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "fit" => Some(Target::Fit),
            "edm" => Some(Target::Edm),
            _ => None,
        }
    }
}

/// An ETM-INV's `config.json` (the `kind` key is the reader's and the writer's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EtmInvConfig {
    pub etm: EtmConfig,
    pub train: FitOptions,
    pub target: Target,
    /// The EDM of `--target edm` as recorded: absolute, or relative to this folder (module docs).
    pub edm: Option<String>,
    pub dataset_manifest_sha256: String,
    /// The ETM-INV it was fine-tuned from (`--init`), as given.
    pub init: Option<String>,
    pub history: Vec<Epoch>,
}

impl ModelConfig for EtmInvConfig {
    const KIND: &'static str = KIND;
}

/// An ETM-INV folder read back: its config and its EDM's folder resolved.
#[derive(Clone, Debug)]
pub struct EtmInvFolder {
    pub dir: PathBuf,
    pub config: EtmInvConfig,
    /// The EDM its config records (`None` when it records none), resolved against
    /// [`EtmInvFolder::dir`]; [`EtmInvFolder::targets_edm`] is the one its targets were read with.
    pub edm_dir: Option<PathBuf>,
}

impl EtmInvFolder {
    /// Reads `dir/config.json`; a folder of another kind is an error naming the file.
    pub fn read(dir: &Path) -> Result<Self> {
        let config: EtmInvConfig =
            json_file::read_kind(&dir.join(CONFIG_FILE), KIND, "an ETM-INV config")?;
        let edm_dir = config
            .edm
            .as_deref()
            .map(|edm| json_file::resolve(dir, edm));
        Ok(Self {
            dir: dir.to_path_buf(),
            config,
            edm_dir,
        })
    }
    /// The EDM whose readings were its targets: `None` for fit targets, or for EDM targets
    /// without a recorded EDM.
    pub fn targets_edm(&self) -> Option<&Path> {
        match self.config.target {
            Target::Edm => self.edm_dir.as_deref(),
            Target::Fit => None,
        }
    }
    /// The network, of the sizes its config records.
    pub fn load_model(&self) -> Result<Mlp> {
        etm::load(&self.dir, &self.config.etm.inv_dims())
    }
}
