//! Minimal `.npy` / `.npz` reading and writing (NumPy format 1.0-3.0): little-endian `f4`, `f8`,
//! `i4`, `i8`, `u4`, `u8`, `u1`, C or Fortran order. Enough for FLAME files converted with
//! `numpy.savez`; no pickle objects.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

use crate::error::{ModelsError, Result};

/// An array as `f64`, row-major, with its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

impl Array {
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

fn bad(path: &str, what: impl Into<String>) -> ModelsError {
    ModelsError::Npy {
        path: path.into(),
        what: what.into(),
    }
}

/// Parses one `.npy` payload.
pub fn parse_npy(bytes: &[u8], path: &str) -> Result<Array> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(path, "not a .npy array (magic missing)"));
    }
    let major = bytes[6];
    let (hlen, start) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad(path, "truncated header"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(bad(path, format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(
        bytes
            .get(start..start + hlen)
            .ok_or_else(|| bad(path, "truncated header"))?,
    )
    .map_err(|_| bad(path, "header is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let k = header.find(&format!("'{key}'"))?;
        let rest = &header[k + key.len() + 2..];
        let colon = rest.find(':')?;
        Some(rest[colon + 1..].trim_start())
    };
    let descr = field("descr")
        .and_then(|s| s.strip_prefix('\''))
        .and_then(|s| s.split('\'').next())
        .ok_or_else(|| bad(path, "no descr in header"))?;
    let fortran = field("fortran_order").is_some_and(|s| s.starts_with("True"));
    let shape_txt = field("shape")
        .and_then(|s| s.strip_prefix('('))
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad(path, "no shape in header"))?;
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| bad(path, format!("bad shape `{shape_txt}`")))
        })
        .collect::<Result<_>>()?;
    let count: usize = shape.iter().product();
    let body = &bytes[start + hlen..];
    let (size, conv): (usize, fn(&[u8]) -> f64) = match descr {
        "<f8" => (8, |b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))),
        "<f4" => (4, |b| {
            f64::from(f32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
        }),
        "<i8" => (8, |b| {
            i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f64
        }),
        "<i4" => (4, |b| {
            f64::from(i32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
        }),
        "<u8" => (8, |b| {
            u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f64
        }),
        "<u4" => (4, |b| {
            f64::from(u32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
        }),
        "|u1" | "<u1" => (1, |b| f64::from(b[0])),
        other => {
            return Err(bad(
                path,
                format!("unsupported dtype `{other}` (need little-endian f4/f8/i4/i8/u4/u8/u1)"),
            ));
        }
    };
    if body.len() < count * size {
        return Err(bad(
            path,
            format!("truncated data: {} bytes for {count} × {size}", body.len()),
        ));
    }
    let mut data: Vec<f64> = body[..count * size].chunks_exact(size).map(conv).collect();
    if fortran && shape.len() > 1 {
        // Column-major → row-major.
        let mut out = vec![0.0; count];
        let mut idx = vec![0usize; shape.len()];
        for (k, x) in data.iter().enumerate() {
            // k enumerates Fortran order: first index fastest.
            let mut rem = k;
            for (d, n) in shape.iter().enumerate() {
                idx[d] = rem % n;
                rem /= n;
            }
            let mut flat = 0;
            for (d, n) in shape.iter().enumerate() {
                flat = flat * n + idx[d];
            }
            out[flat] = *x;
        }
        data = out;
    }
    Ok(Array { shape, data })
}

/// Reads every array of a `.npz` file.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, Array>> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| ModelsError::io(path, e))?;
    let mut zip = zip::ZipArchive::new(file)
        .map_err(|e| bad(&name, format!("not a .npz (zip) file: {e}")))?;
    let mut out = BTreeMap::new();
    for i in 0..zip.len() {
        let mut f = zip.by_index(i).map_err(|e| bad(&name, e.to_string()))?;
        let key = f.name().trim_end_matches(".npy").to_string();
        let mut buf = Vec::new();
        f.read_to_end(&mut buf)
            .map_err(|e| ModelsError::io(path, e))?;
        let arr = parse_npy(&buf, &format!("{name}:{key}"))?;
        out.insert(key, arr);
    }
    Ok(out)
}

/// `.npy` bytes of an `f64` array (C order). Also used by tests to write FLAME-layout files.
pub fn npy_f64(shape: &[usize], data: &[f64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape_txt}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

/// Writes a `.npz` (stored, not compressed) of `f64` arrays.
pub fn write_npz(path: &Path, arrays: &[(&str, Vec<usize>, Vec<f64>)]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| ModelsError::io(path, e))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (key, shape, data) in arrays {
        zip.start_file(format!("{key}.npy"), opts)
            .map_err(|e| bad(&path.display().to_string(), e.to_string()))?;
        zip.write_all(&npy_f64(shape, data))
            .map_err(|e| ModelsError::io(path, e))?;
    }
    zip.finish()
        .map_err(|e| bad(&path.display().to_string(), e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_fortran_order() {
        let a = parse_npy(&npy_f64(&[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), "t").unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let mut bytes = npy_f64(&[2, 3], &[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        let s = String::from_utf8_lossy(&bytes[10..])
            .replace("'fortran_order': False", "'fortran_order': True ");
        let hlen = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
        bytes.splice(10..10 + hlen, s.as_bytes()[..hlen].iter().copied());
        let f = parse_npy(&bytes, "t").unwrap();
        assert_eq!(f.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn garbage_is_a_clear_error() {
        assert!(
            parse_npy(b"hello world", "x.npy")
                .unwrap_err()
                .to_string()
                .contains("x.npy")
        );
    }
}
