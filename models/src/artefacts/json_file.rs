//! The JSON files of the artefact folders, read and written the one way every folder type of
//! [`crate::artefacts`] uses: read whole and parsed with the file's path in every error
//! ([`ModelsError::Storage`]); written pretty-printed through a [`serde_json::Value`], whose map
//! (serde_json without `preserve_order`) sorts the keys at every level, so a file reads as the
//! `serde_json::json!` writers before these types wrote it, byte for byte, whatever order a
//! struct declares its fields in.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::error::{ModelsError, Result};
use crate::etm::{self, Mlp};

/// Every model folder's config file name.
pub const CONFIG_FILE: &str = "config.json";

/// A model folder's `config.json` type: its `kind` and the one way it is written (the reader,
/// which resolves what the config records, is each folder type's own).
pub trait ModelConfig: Serialize + Sized {
    /// The `kind` key the reader demands.
    const KIND: &'static str;
    /// Saves `model` with this config into `dir` ([`etm::save`]: weights, then config, each
    /// renamed into place).
    fn save(&self, model: &Mlp, dir: &Path) -> Result<()> {
        let path = dir.join(CONFIG_FILE);
        etm::save(model, &value(self, Some(Self::KIND), &path)?, dir)
    }
    /// Writes this config alone into `dir` (beside weights copied there).
    fn write_config(&self, dir: &Path) -> Result<()> {
        write(&dir.join(CONFIG_FILE), self, Some(Self::KIND))
    }
}

/// `path` parsed as `T`; `what` names the artefact in errors (`an ETM config`).
pub fn read<T: DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ModelsError::storage(path, format!("cannot read {what}: {e}")))?;
    serde_json::from_str(&text).map_err(|e| ModelsError::storage(path, format!("not {what}: {e}")))
}

/// [`read`] of a file whose `kind` key must be `kind`: another kind, or none, is an error that
/// names it.
pub fn read_kind<T: DeserializeOwned>(path: &Path, kind: &str, what: &str) -> Result<T> {
    let v: Value = read(path, what)?;
    match v.get("kind") {
        Some(Value::String(k)) if k == kind => {}
        Some(other) => {
            return Err(ModelsError::storage(
                path,
                format!("not {what} (kind {other}, expected \"{kind}\")"),
            ));
        }
        None => {
            return Err(ModelsError::storage(
                path,
                format!("not {what} (no kind, expected \"{kind}\")"),
            ));
        }
    }
    serde_json::from_value(v).map_err(|e| ModelsError::storage(path, format!("not {what}: {e}")))
}

/// `value` as a JSON value with sorted keys, with `"kind": kind` added when given; `path` is
/// where it is going, for the error.
pub fn value<T: Serialize>(value: &T, kind: Option<&str>, path: &Path) -> Result<Value> {
    let mut v = serde_json::to_value(value)
        .map_err(|e| ModelsError::storage(path, format!("cannot serialise: {e}")))?;
    if let (Some(kind), Value::Object(map)) = (kind, &mut v) {
        map.insert("kind".into(), Value::String(kind.into()));
    }
    Ok(v)
}

/// The text [`write`] writes for `value`.
pub fn text<T: Serialize>(value: &T, kind: Option<&str>, path: &Path) -> Result<String> {
    serde_json::to_string_pretty(&self::value(value, kind, path)?)
        .map_err(|e| ModelsError::storage(path, format!("cannot serialise: {e}")))
}

/// Writes `value` (with `kind` when given) to `path`, creating its folder.
pub fn write<T: Serialize>(path: &Path, value: &T, kind: Option<&str>) -> Result<()> {
    let text = text(value, kind, path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| ModelsError::storage(dir, format!("cannot create: {e}")))?;
    }
    std::fs::write(path, text).map_err(|e| ModelsError::storage(path, format!("cannot write: {e}")))
}

/// `relative` (as a folder's file records it) resolved against `base`, the folder of that file:
/// an absolute path stays as it is.
pub fn resolve(base: &Path, relative: &str) -> std::path::PathBuf {
    let p = Path::new(relative);
    if p.is_relative() {
        base.join(p)
    } else {
        p.to_path_buf()
    }
}
