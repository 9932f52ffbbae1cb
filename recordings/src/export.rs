//! Export of a dataset for Python users: one **safetensors** file.
//!
//! Why safetensors: numpy, torch, jax (and others) open it with the one `safetensors` pip
//! package and no code from us (`safetensors.numpy.load_file("x.safetensors")`), it is a
//! trivial, safe format (no pickle), and it is easy to write by hand: an 8-byte little-endian
//! header length, a JSON header (`{"name": {"dtype", "shape", "data_offsets"}, …,
//! "__metadata__": {str: str}}`, padded with spaces to a multiple of 8 bytes), then the raw
//! little-endian tensor bytes, contiguous, in header-offset order.
//!
//! Written here rather than with the `safetensors` crate (which the tests use to read our files back),
//! for two reasons: the crate's `serialize` takes the metadata as a `HashMap`, whose order
//! differs between map instances, so the same export would not give the same bytes (ours writes the
//! header with sorted keys); and it needs every tensor in memory at once, while the image blob here is
//! streamed from a temporary file (an export of 10,000 224² images is about 500 MB).
//!
//! Tensors (N = exported samples, in index order, after the status filter):
//!
//! | name | dtype | shape | content |
//! |---|---|---|---|
//! | `index` | U64 | \[N\] | sample index |
//! | `status` | U8 | \[N\] | 0 ok, 1 diverged, 2 not settled |
//! | `command` | F32 | \[N, 32\] | normalised command, actuator table order |
//! | `positions_si` | F32 | \[N, 32\] | actuator positions reached, m or rad |
//! | `landmarks_px` | F32 | \[N, 70, 2\] | landmarks in image pixels (x right, y down) |
//! | `landmarks_world_m` | F32 | \[N, 70, 3\] | landmarks in the world frame, metres |
//! | `landmarks_visible` | U8 | \[N, 70\] | 1 visible, 0 hidden |
//! | `image_offsets` | U64 | \[N + 1\] | only with [`ImageExport::Blob`]: image `i` is `image_bytes[off[i]..off[i+1]]` (empty: no image) |
//! | `image_bytes` | U8 | \[total\] | only with [`ImageExport::Blob`]: the encoded PNG/JPEG files, concatenated |
//!
//! With [`ImageExport::PngFolder`] the images are files `<out stem>_images/<index, 10 digits>.png`
//! (`.jpg` for JPEG) beside the output. `__metadata__` holds `manifest_sha256` (of the dataset's
//! `manifest.json`), `dataset_id`, `config_hash`, `seed`, `filter`, `status_codes`, `images`,
//! `actuators` (names, comma-separated, in command order) and `tensors` (a JSON object of
//! one-line descriptions).

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::{RecordingsError, Result};
use crate::fsutil;
use crate::manifest::{manifest_sha256, sorted_json};
use crate::reader::{Dataset, StatusFilter};
use crate::sample::Sample;

/// Where the images go.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImageExport {
    /// No images (reads only the sample metadata: fast).
    #[default]
    None,
    /// One file per sample in `<out stem>_images/`.
    PngFolder,
    /// `image_bytes` + `image_offsets` tensors in the safetensors file.
    Blob,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ExportOptions {
    pub filter: StatusFilter,
    pub images: ImageExport,
}

/// What [`export_safetensors`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExportReport {
    pub path: PathBuf,
    pub samples: u64,
    pub bytes: u64,
    pub images_dir: Option<PathBuf>,
}

fn filter_name(f: &StatusFilter) -> String {
    match f {
        StatusFilter::All => "all".into(),
        StatusFilter::Only(s) => s.as_str().into(),
        StatusFilter::AnyOf(v) => v.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(","),
    }
}

/// The folder PNG files go to for output `out`.
pub fn images_dir_for(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "export".into());
    fsutil::parent_dir(out).join(format!("{stem}_images"))
}

struct Tensor {
    name: &'static str,
    dtype: &'static str,
    shape: Vec<u64>,
    data: Vec<u8>,
}

#[derive(Default)]
struct Columns {
    n: u64,
    index: Vec<u8>,
    status: Vec<u8>,
    command: Vec<u8>,
    positions_si: Vec<u8>,
    landmarks_px: Vec<u8>,
    landmarks_world_m: Vec<u8>,
    landmarks_visible: Vec<u8>,
    image_offsets: Vec<u8>,
    image_total: u64,
}

fn push_f32s(out: &mut Vec<u8>, values: impl Iterator<Item = f64>) {
    for v in values {
        out.extend_from_slice(&(v as f32).to_le_bytes());
    }
}

impl Columns {
    fn push(&mut self, s: &Sample) -> Result<()> {
        s.validate()?;
        self.n += 1;
        self.index.extend_from_slice(&s.index.to_le_bytes());
        self.status.push(s.status.code());
        push_f32s(&mut self.command, s.command.iter().copied());
        push_f32s(&mut self.positions_si, s.positions_si.iter().copied());
        push_f32s(
            &mut self.landmarks_px,
            s.landmarks_px.iter().flatten().copied(),
        );
        push_f32s(
            &mut self.landmarks_world_m,
            s.landmarks_world_m.iter().flatten().copied(),
        );
        self.landmarks_visible
            .extend(s.landmarks_visible.iter().map(|&v| v as u8));
        Ok(())
    }
}

/// Exports the dataset in `dataset_dir` to the safetensors file `out` (written through a
/// `.tmp`; an existing file is replaced).
pub fn export_safetensors(
    dataset_dir: &Path,
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportReport> {
    use facetwin_mjcf::actuators::{ACTUATOR_COUNT, ACTUATORS};
    use facetwin_mjcf::landmarks::LANDMARK_COUNT;

    let ds = Dataset::open(dataset_dir)?;
    let manifest_hash = manifest_sha256(dataset_dir)?;
    let mut cols = Columns::default();
    let blob_tmp = PathBuf::from(format!("{}.blob{}", out.display(), fsutil::TMP_SUFFIX));
    let mut images_dir = None;
    match opts.images {
        ImageExport::None => {
            for meta in ds.metadata(opts.filter.clone()) {
                cols.push(&meta?.sample)?;
            }
        }
        ImageExport::PngFolder => {
            let dir = images_dir_for(out);
            fs::create_dir_all(&dir).map_err(|e| RecordingsError::io(&dir, e))?;
            for s in ds.samples(opts.filter.clone()) {
                let s = s?;
                cols.push(&s)?;
                if !s.image.is_empty() {
                    let ext = if s.image_format == "jpeg" {
                        "jpg"
                    } else {
                        "png"
                    };
                    let p = dir.join(format!("{:010}.{ext}", s.index));
                    fs::write(&p, &s.image).map_err(|e| RecordingsError::io(&p, e))?;
                }
            }
            images_dir = Some(dir);
        }
        ImageExport::Blob => {
            let f = File::create(&blob_tmp).map_err(|e| RecordingsError::io(&blob_tmp, e))?;
            let mut blob = BufWriter::new(f);
            cols.image_offsets.extend_from_slice(&0u64.to_le_bytes());
            for s in ds.samples(opts.filter.clone()) {
                let s = s?;
                cols.push(&s)?;
                blob.write_all(&s.image)
                    .map_err(|e| RecordingsError::io(&blob_tmp, e))?;
                cols.image_total += s.image.len() as u64;
                cols.image_offsets
                    .extend_from_slice(&cols.image_total.to_le_bytes());
            }
            blob.flush()
                .map_err(|e| RecordingsError::io(&blob_tmp, e))?;
        }
    }

    let n = cols.n;
    let a = ACTUATOR_COUNT as u64;
    let l = LANDMARK_COUNT as u64;
    // Widest dtypes first, so every tensor starts aligned to its element size.
    let mut tensors = vec![Tensor {
        name: "index",
        dtype: "U64",
        shape: vec![n],
        data: cols.index,
    }];
    if opts.images == ImageExport::Blob {
        tensors.push(Tensor {
            name: "image_offsets",
            dtype: "U64",
            shape: vec![n + 1],
            data: cols.image_offsets,
        });
    }
    tensors.extend([
        Tensor {
            name: "command",
            dtype: "F32",
            shape: vec![n, a],
            data: cols.command,
        },
        Tensor {
            name: "positions_si",
            dtype: "F32",
            shape: vec![n, a],
            data: cols.positions_si,
        },
        Tensor {
            name: "landmarks_px",
            dtype: "F32",
            shape: vec![n, l, 2],
            data: cols.landmarks_px,
        },
        Tensor {
            name: "landmarks_world_m",
            dtype: "F32",
            shape: vec![n, l, 3],
            data: cols.landmarks_world_m,
        },
        Tensor {
            name: "landmarks_visible",
            dtype: "U8",
            shape: vec![n, l],
            data: cols.landmarks_visible,
        },
        Tensor {
            name: "status",
            dtype: "U8",
            shape: vec![n],
            data: cols.status,
        },
    ]);

    let descriptions = json!({
        "index": "sample index (U64 [N])",
        "status": "0 ok, 1 diverged, 2 not settled (U8 [N])",
        "command": "normalised command 0..1 per actuator, actuator table order (F32 [N,32])",
        "positions_si": "actuator positions reached, m or rad (F32 [N,32])",
        "landmarks_px": "68 iBUG landmarks + 2 pupils in image pixels, x right, y down (F32 [N,70,2])",
        "landmarks_world_m": "the same landmarks in the world frame, metres (F32 [N,70,3])",
        "landmarks_visible": "1 visible, 0 hidden (U8 [N,70])",
        "image_offsets": "image i is image_bytes[off[i]..off[i+1]], empty when absent (U64 [N+1], blob export only)",
        "image_bytes": "encoded images (PNG/JPEG) concatenated (U8 [total], blob export only)",
    });
    let images = match (&opts.images, &images_dir) {
        (ImageExport::PngFolder, Some(d)) => {
            format!(
                "png_folder:{}",
                d.file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            )
        }
        (ImageExport::Blob, _) => "blob".into(),
        _ => "none".into(),
    };
    let m = ds.manifest();
    let metadata = json!({
        "format": "facetwin-export-1",
        "manifest_sha256": manifest_hash,
        "dataset_id": m.dataset_id,
        "config_hash": m.config_hash,
        "seed": m.seed.to_string(),
        "filter": filter_name(&opts.filter),
        "status_codes": "0=ok,1=diverged,2=not_settled,3=safety",
        "images": images,
        "actuators": ACTUATORS.iter().map(|x| x.name).collect::<Vec<_>>().join(","),
        "tensors": sorted_json(&descriptions).to_string(),
    });

    let mut header = serde_json::Map::new();
    let mut offset = 0u64;
    let mut entry = |name: &str, dtype: &str, shape: &[u64], len: u64| {
        header.insert(
            name.to_string(),
            json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, offset + len] }),
        );
        offset += len;
    };
    for t in &tensors {
        entry(t.name, t.dtype, &t.shape, t.data.len() as u64);
    }
    if opts.images == ImageExport::Blob {
        entry("image_bytes", "U8", &[cols.image_total], cols.image_total);
    }
    header.insert("__metadata__".into(), metadata);
    let bytes = write_with_header(out, header, |w| {
        for t in &tensors {
            w.write_all(&t.data)?;
        }
        if opts.images == ImageExport::Blob {
            io::copy(&mut File::open(&blob_tmp)?, w)?;
        }
        Ok(())
    })?;
    if opts.images == ImageExport::Blob {
        fs::remove_file(&blob_tmp).map_err(|e| RecordingsError::io(&blob_tmp, e))?;
    }
    Ok(ExportReport {
        path: out.to_path_buf(),
        samples: n,
        bytes,
        images_dir,
    })
}

/// Reads a safetensors header back: (header JSON, offset of the data section).
pub fn read_safetensors_header(path: &Path) -> Result<(Value, u64)> {
    use std::io::Read;
    let mut f = File::open(path).map_err(|e| RecordingsError::io(path, e))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .map_err(|e| RecordingsError::io(path, e))?;
    let n = u64::from_le_bytes(len);
    if n > 100 << 20 {
        return Err(RecordingsError::Corrupt {
            path: path.to_path_buf(),
            what: format!("safetensors header of {n} bytes"),
        });
    }
    let mut buf = vec![0u8; n as usize];
    f.read_exact(&mut buf)
        .map_err(|e| RecordingsError::io(path, e))?;
    let v = serde_json::from_slice(&buf).map_err(|e| RecordingsError::Json {
        path: path.to_path_buf(),
        source: e,
    })?;
    Ok((v, 8 + n))
}

/// One tensor for [`write_safetensors`]: name, safetensors dtype (`F32`, `U8`, `U64`, ...),
/// shape, little-endian bytes.
pub struct TensorData {
    pub name: String,
    pub dtype: &'static str,
    pub shape: Vec<u64>,
    pub data: Vec<u8>,
}

/// Writes a safetensors file (through `.tmp`, fsync, rename) with string `metadata`. Returns its size.
pub fn write_safetensors(
    out: &Path,
    tensors: &[TensorData],
    metadata: &serde_json::Map<String, Value>,
) -> Result<u64> {
    let mut header = serde_json::Map::new();
    let mut offset = 0u64;
    for t in tensors {
        let len = t.data.len() as u64;
        header.insert(
            t.name.clone(),
            json!({ "dtype": t.dtype, "shape": t.shape, "data_offsets": [offset, offset + len] }),
        );
        offset += len;
    }
    let meta: serde_json::Map<String, Value> = metadata
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                match v {
                    Value::String(_) => v.clone(),
                    other => Value::String(other.to_string()),
                },
            )
        })
        .collect();
    header.insert("__metadata__".into(), Value::Object(meta));
    write_with_header(out, header, |w| {
        for t in tensors {
            w.write_all(&t.data)?;
        }
        Ok(())
    })
}

/// Writes `header` (padded to 8 bytes, as safetensors requires) and the data `body` writes,
/// through `.tmp` + fsync + rename. Returns the file size.
fn write_with_header(
    out: &Path,
    header: serde_json::Map<String, Value>,
    body: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> Result<u64> {
    let mut header_text = sorted_json(&Value::Object(header)).to_string();
    while !header_text.len().is_multiple_of(8) {
        header_text.push(' ');
    }
    let tmp = fsutil::tmp_path(out);
    let write_all = || -> io::Result<u64> {
        let mut w = BufWriter::new(File::create(&tmp)?);
        w.write_all(&(header_text.len() as u64).to_le_bytes())?;
        w.write_all(header_text.as_bytes())?;
        body(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        Ok(f.metadata()?.len())
    };
    let bytes = write_all().map_err(|e| RecordingsError::io(&tmp, e))?;
    fsutil::commit_tmp(&tmp, out)?;
    Ok(bytes)
}
