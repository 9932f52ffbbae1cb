//! `merge`: join dataset folders made by separate jobs (`--shard K/N`, resumed runs, other
//! machines) into one.
//!
//! Every input must be part of the same dataset: equal format version, `config_hash`, seed,
//! model hashes, planned total and shard size (else [`RecordingsError::MergeMismatch`] naming
//! the field and both values with their folders). A shard that is in several inputs is taken
//! once if it is byte-identical in all of them (generation is deterministic; the report lists
//! it under `duplicates`), and refused if not ([`RecordingsError::MergeConflict`]).
//!
//! Shards are hard-linked into `out` (copied through a `.tmp` + fsync + rename where a hard
//! link is impossible, e.g. across file systems); the one manifest is written last, atomically,
//! so an interrupted merge leaves no manifest and can be re-run. The result is then
//! [`verify`]-ed; [`MergeReport::is_ok`] combines that with the absence of conflicts. Sample
//! indices no input has are reported as `missing` (the merged dataset can be resumed).

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::error::{RecordingsError, Result};
use crate::fsutil;
use crate::manifest::{Manifest, ShardInfo, manifest_path};
use crate::verify::{VerifyReport, verify};

/// A shard found in more than one input (identical in all).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DuplicateShard {
    pub file: String,
    pub indices: Range<u64>,
    /// Every input that had it (the first one is the copy used).
    pub inputs: Vec<PathBuf>,
}

/// The result of [`merge`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MergeReport {
    pub out: PathBuf,
    pub shards: usize,
    pub samples: u64,
    /// Sample index ranges in more than one input.
    pub duplicates: Vec<DuplicateShard>,
    /// Sample index ranges in no input.
    pub missing: Vec<Range<u64>>,
    /// [`verify`] of the merged folder.
    pub verify: VerifyReport,
}

impl MergeReport {
    pub fn is_ok(&self) -> bool {
        self.verify.is_ok()
    }

    pub fn is_complete(&self) -> bool {
        self.verify.is_complete()
    }
}

fn same<T: PartialEq + ToString>(field: &str, a: (&Path, &T), b: (&Path, &T)) -> Result<()> {
    if a.1 == b.1 {
        return Ok(());
    }
    Err(RecordingsError::MergeMismatch {
        field: field.into(),
        a_path: a.0.to_path_buf(),
        a: a.1.to_string(),
        b_path: b.0.to_path_buf(),
        b: b.1.to_string(),
    })
}

/// Puts `src` at `dst`: hard link, or a durable copy.
fn link_or_copy(src: &Path, dst: &Path) -> Result<()> {
    if dst.exists() {
        fs::remove_file(dst).map_err(|e| RecordingsError::io(dst, e))?;
    }
    if fs::hard_link(src, dst).is_ok() {
        return Ok(());
    }
    let tmp = fsutil::tmp_path(dst);
    let mut from = File::open(src).map_err(|e| RecordingsError::io(src, e))?;
    let mut to = File::create(&tmp).map_err(|e| RecordingsError::io(&tmp, e))?;
    io::copy(&mut from, &mut to).map_err(|e| RecordingsError::io(&tmp, e))?;
    to.sync_all().map_err(|e| RecordingsError::io(&tmp, e))?;
    drop(to);
    fs::rename(&tmp, dst).map_err(|e| RecordingsError::io(dst, e))
}

/// Merges the datasets in `inputs` into the new dataset folder `out` (created; it must not
/// hold a manifest yet and must not be one of the inputs).
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeReport> {
    let Some(first_dir) = inputs.first() else {
        return Err(RecordingsError::Invalid {
            what: "merge needs at least one input dataset".into(),
        });
    };
    let out_manifest = manifest_path(out);
    if out_manifest.exists() {
        return Err(RecordingsError::ManifestExists { path: out_manifest });
    }
    let manifests: Vec<(PathBuf, Manifest)> = inputs
        .iter()
        .map(|d| Manifest::open(d).map(|m| (d.clone(), m)))
        .collect::<Result<_>>()?;
    if let (Ok(o), true) = (out.canonicalize(), out.exists()) {
        for d in inputs {
            if d.canonicalize().ok().as_ref() == Some(&o) {
                return Err(RecordingsError::Invalid {
                    what: format!("merge output {} is one of the inputs", out.display()),
                });
            }
        }
    }
    let (_, m0) = &manifests[0];
    for (dir, m) in &manifests[1..] {
        let a = first_dir.as_path();
        let b = dir.as_path();
        same(
            "format_version",
            (a, &m0.format_version),
            (b, &m.format_version),
        )?;
        same("config_hash", (a, &m0.config_hash), (b, &m.config_hash))?;
        same("seed", (a, &m0.seed), (b, &m.seed))?;
        same(
            "model_hashes",
            (a, &m0.model_hashes.join(",")),
            (b, &m.model_hashes.join(",")),
        )?;
        same(
            "total_samples",
            (a, &m0.total_samples),
            (b, &m.total_samples),
        )?;
        same("shard_size", (a, &m0.shard_size), (b, &m.shard_size))?;
    }

    // first_index -> (shard, source folder, all folders that have it)
    let mut chosen: BTreeMap<u64, (ShardInfo, PathBuf, Vec<PathBuf>)> = BTreeMap::new();
    for (dir, m) in &manifests {
        for s in &m.shards {
            match chosen.get_mut(&s.first_index) {
                None => {
                    chosen.insert(s.first_index, (s.clone(), dir.clone(), vec![dir.clone()]));
                }
                Some((have, have_dir, all)) => {
                    if have != s {
                        return Err(RecordingsError::MergeConflict {
                            indices: s.indices(),
                            a_path: have_dir.join(&have.file),
                            a_sha256: have.sha256.clone(),
                            b_path: dir.join(&s.file),
                            b_sha256: s.sha256.clone(),
                        });
                    }
                    all.push(dir.clone());
                }
            }
        }
    }

    fs::create_dir_all(out).map_err(|e| RecordingsError::io(out, e))?;
    let mut merged = Manifest::new(m0.spec())?;
    let mut duplicates = Vec::new();
    for (info, src_dir, all) in chosen.into_values() {
        link_or_copy(&src_dir.join(&info.file), &out.join(&info.file))?;
        if all.len() > 1 {
            duplicates.push(DuplicateShard {
                file: info.file.clone(),
                indices: info.indices(),
                inputs: all,
            });
        }
        merged.insert_shard(out, info)?;
    }
    fsutil::fsync_dir(out)?;
    merged.write(out)?;
    let verify = verify(out)?;
    Ok(MergeReport {
        out: out.to_path_buf(),
        shards: merged.shards.len(),
        samples: merged.finished_samples(),
        duplicates,
        missing: merged.missing_indices(),
        verify,
    })
}
