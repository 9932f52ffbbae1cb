//! A prototype face set (`facetwin faces generate --prototypes N`: the seven prototype
//! expressions on N morphologies) read back: the class of every face, its other tensors and its
//! images. The one reader that `eval representations`, `eval imitation` and `edm calibrate` share.

use std::path::{Path, PathBuf};

use crate::error::{Context, Result, bail};
use facetwin_recordings::export::read_safetensors_header;
use facetwin_sim::RgbImage;

use crate::faces::PROTOTYPES;

/// A prototype set's `faces.safetensors`, read whole.
pub struct PrototypeSet {
    pub path: PathBuf,
    bytes: Vec<u8>,
    header: serde_json::Value,
    start: u64,
    /// Index into [`PROTOTYPES`] of every face.
    pub class: Vec<usize>,
}

impl PrototypeSet {
    /// Opens `dir/faces.safetensors`; a faces file without prototype classes is refused.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join("faces.safetensors");
        let (header, start) = read_safetensors_header(&path)?;
        let bytes =
            std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let not_prototypes = || {
            format!(
                "{}: not a prototype set (classes missing); make one with `facetwin faces generate --prototypes 20`",
                path.display()
            )
        };
        let (_, class) =
            tensor_f32(&bytes, &header, start, "class").with_context(not_prototypes)?;
        let class: Vec<usize> = class.iter().map(|&c| c as usize).collect();
        if class.is_empty() || class.iter().any(|&c| c >= PROTOTYPES.len()) {
            bail!(not_prototypes());
        }
        Ok(Self {
            path,
            bytes,
            header,
            start,
            class,
        })
    }

    /// A tensor as f64 with its shape.
    pub fn tensor(&self, name: &str) -> Result<(Vec<usize>, Vec<f64>)> {
        tensor_f32(&self.bytes, &self.header, self.start, name)
            .with_context(|| format!("{}: tensor `{name}`", self.path.display()))
    }

    /// Every face's image, decoded; one per class entry.
    pub fn images(&self) -> Result<Vec<RgbImage>> {
        let pngs = crate::edm::face_pngs(&self.bytes, &self.header, self.start)?;
        if pngs.len() != self.class.len() {
            bail!(
                "{}: {} images for {} faces",
                self.path.display(),
                pngs.len(),
                self.class.len()
            );
        }
        pngs.iter()
            .enumerate()
            .map(|(i, png)| {
                crate::image::decode(png)
                    .with_context(|| format!("{}: image {i}", self.path.display()))
            })
            .collect()
    }

    /// SHA-256 of the file.
    pub fn sha256(&self) -> String {
        facetwin_recordings::fsutil::sha256_hex(&self.bytes)
    }
}

fn tensor_f32(
    bytes: &[u8],
    header: &serde_json::Value,
    start: u64,
    name: &str,
) -> Result<(Vec<usize>, Vec<f64>)> {
    let raw = crate::edm::tensor_bytes(bytes, header, start, name)?;
    let t = &header[name];
    let shape: Vec<usize> = t["shape"]
        .as_array()
        .context("shape")?
        .iter()
        .filter_map(|x| x.as_u64())
        .map(|x| x as usize)
        .collect();
    let v = match t["dtype"].as_str() {
        Some("F32") => raw
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        Some("U8") => raw.iter().map(|&x| f64::from(x)).collect(),
        other => bail!("tensor `{name}`: dtype {other:?} not expected"),
    };
    Ok((shape, v))
}
