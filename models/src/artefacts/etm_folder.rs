//! An ETM folder (`facetwin train etm`): `model.safetensors` (see [`crate::etm`]), `config.json`
//! ([`EtmFolderConfig`], `"kind": "etm"`), the models of its λ sweep in `lambda-<λ>/` (each an
//! ETM folder of its own, without a sweep), and, once a mapping is chosen for it, the CLI's
//! `refine.json` (the refinement and gain `imitate` follows; read and written by the CLI's
//! `transfer` module, not here).
//!
//! The config names the ETM-INV it was trained through: an absolute folder as training records
//! it, or one relative to the ETM's own folder (the checked-in default models, `../etm_inv`); the
//! sweep's folders are relative to it too. [`EtmFolder::read`] resolves both, nobody else does.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::etm_inv_folder::{EtmInvFolder, Target};
use super::json_file::{self, ModelConfig};
use crate::error::Result;
use crate::etm::{self, Epoch, EtmConfig, FitOptions, Mlp};

/// `kind` of an ETM's `config.json`.
pub const KIND: &str = "etm";
pub use super::json_file::CONFIG_FILE;

/// The human faces whose EDM readings joined an ETM's training as unpaired `L_rec` rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanFaces {
    /// The face set's folder, absolute.
    pub path: String,
    /// SHA-256 of its `faces.safetensors`.
    pub sha256: String,
    /// How many faces (rows) it gave.
    pub faces: usize,
}

/// One ETM of the λ sweep: its validation command MSE decides.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepEntry {
    pub lambda_rec: f64,
    /// Folder of the model, relative to the chosen ETM's folder.
    pub dir: String,
    pub validation_command_mse: f64,
    pub epochs: usize,
}

/// The folder name of the swept model with this λ.
pub fn lambda_dir(lambda_rec: f64) -> String {
    format!("lambda-{lambda_rec}")
}

/// An ETM's `config.json` (the `kind` key is the reader's and the writer's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EtmFolderConfig {
    pub etm: EtmConfig,
    pub train: FitOptions,
    pub target: Target,
    pub dataset_manifest_sha256: String,
    /// The ETM-INV it was trained through as recorded: absolute, or relative to this folder.
    pub inv: String,
    pub history: Vec<Epoch>,
    pub validation_command_mse: f64,
    /// `None` (written as `null`) when trained on the robot's pairs alone.
    pub human_faces: Option<HumanFaces>,
    /// The whole λ sweep, in the chosen ETM's folder only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda_sweep: Option<Vec<SweepEntry>>,
}

impl ModelConfig for EtmFolderConfig {
    const KIND: &'static str = KIND;
}

/// An ETM folder read back: its config, its ETM-INV's folder and its sweep's folders resolved.
#[derive(Clone, Debug)]
pub struct EtmFolder {
    pub dir: PathBuf,
    pub config: EtmFolderConfig,
    /// The ETM-INV it was trained through, resolved against [`EtmFolder::dir`].
    pub inv_dir: PathBuf,
    /// The λ sweep (empty in a swept model's own folder), each model's folder resolved.
    pub sweep: Vec<(SweepEntry, PathBuf)>,
}

impl EtmFolder {
    /// Reads `dir/config.json`; a folder of another kind is an error naming the file.
    pub fn read(dir: &Path) -> Result<Self> {
        let config: EtmFolderConfig =
            json_file::read_kind(&dir.join(CONFIG_FILE), KIND, "an ETM config")?;
        let inv_dir = json_file::resolve(dir, &config.inv);
        let sweep = config
            .lambda_sweep
            .iter()
            .flatten()
            .map(|s| (s.clone(), json_file::resolve(dir, &s.dir)))
            .collect();
        Ok(Self {
            dir: dir.to_path_buf(),
            config,
            inv_dir,
            sweep,
        })
    }
    /// Its ETM-INV folder, read.
    pub fn inv(&self) -> Result<EtmInvFolder> {
        EtmInvFolder::read(&self.inv_dir)
    }
    /// The network, of the sizes its config records.
    pub fn load_model(&self) -> Result<Mlp> {
        etm::load(&self.dir, &self.config.etm.etm_dims())
    }
}
