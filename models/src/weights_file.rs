//! The bytes of a saved weights file do not depend on the process that wrote it.
//!
//! burn's safetensors store writes its `__metadata__` map (format, producer, version) from a
//! hash map, so two runs of the same training, with bit-identical weights, wrote files whose
//! headers listed those three keys in different orders: different bytes, different checksums.
//! [`canonicalise`] rewrites the header with every map's keys sorted (serde_json's `Map` is a
//! `BTreeMap` here), padded with spaces to 8 bytes as the format recommends; the tensor data is
//! not touched (its offsets are relative to the end of the header).

use std::path::Path;

use crate::error::{ModelsError, Result};

/// Rewrites the safetensors file at `path` with a canonical header (module docs).
pub fn canonicalise(path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).map_err(|e| ModelsError::io(path, e))?;
    let bad = |what: &str| ModelsError::storage(path, format!("not a safetensors file: {what}"));
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| bad("shorter than its header length"))?;
    let header_len =
        usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|_| bad("header too long"))?;
    let end = 8usize
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad("header runs past the end"))?;
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| bad(&e.to_string()))?;
    let mut text = serde_json::to_string(&header).map_err(|e| bad(&e.to_string()))?;
    while text.len() % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - end);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&bytes[end..]);
    std::fs::write(path, out).map_err(|e| ModelsError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(header: &str, data: &[u8]) -> Vec<u8> {
        let mut v = (header.len() as u64).to_le_bytes().to_vec();
        v.extend_from_slice(header.as_bytes());
        v.extend_from_slice(data);
        v
    }

    #[test]
    fn two_key_orders_give_one_file_and_the_data_is_kept() {
        let dir = std::env::temp_dir().join(format!("facetwin-weights-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let data = [1u8, 2, 3, 4];
        let t = r#""w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}"#;
        let a = dir.join("a.safetensors");
        let b = dir.join("b.safetensors");
        std::fs::write(
            &a,
            file(
                &format!(r#"{{"__metadata__":{{"format":"pt","version":"1"}},{t}}}"#),
                &data,
            ),
        )
        .unwrap();
        std::fs::write(
            &b,
            file(
                &format!(r#"{{"__metadata__":{{"version":"1","format":"pt"}},{t}}}"#),
                &data,
            ),
        )
        .unwrap();
        canonicalise(&a).unwrap();
        canonicalise(&b).unwrap();
        let (fa, fb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(fa, fb);
        let n = u64::from_le_bytes(fa[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        assert_eq!(&fa[8 + n..], &data);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_that_is_not_safetensors_is_refused_by_name() {
        let p = std::env::temp_dir().join(format!("facetwin-notst-{}", std::process::id()));
        std::fs::write(&p, b"abc").unwrap();
        let e = canonicalise(&p).unwrap_err().to_string();
        assert!(e.contains("not a safetensors file"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }
}
