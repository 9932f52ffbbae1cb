//! `verify`: read every shard of a dataset back and compare it with the manifest.
//!
//! For each listed shard: the file is present; its size and SHA-256 equal the manifest's; it
//! parses as MCAP (CRCs included) and every sample decodes; its samples are exactly its index
//! range, in order, with the dataset's seed and a known model hash; its status counts equal the
//! manifest's. Across shards: the shard list is consistent (aligned, no index in two shards,
//! totals add up). Each shard is read once: hashing and decoding share the pass.
//!
//! Findings are [`Problem`]s naming the file and the expected and actual values;
//! [`VerifyReport::is_ok`] is true when there are none. Not problems, but reported: shards
//! the plan has and the manifest does not list yet ([`VerifyReport::missing_shards`], a
//! partial or interrupted dataset; [`VerifyReport::is_complete`]), stray `.tmp` files
//! (unfinished writes, ignored), and `.mcap` files the manifest does not list (a shard finished
//! just before a kill, made again on resume).

use std::fmt;
use std::fs::{self, File};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::error::{RecordingsError, Result};
use crate::fsutil::{HashingReader, TMP_SUFFIX};
use crate::manifest::{MANIFEST_FILE, Manifest, StatusCounts};
use crate::reader::ShardReader;
use crate::sample::SampleStatus;

/// What kind of disagreement a [`Problem`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProblemKind {
    /// The shard file is not there (or cannot be opened).
    MissingFile,
    /// File size differs from the manifest.
    Size,
    /// SHA-256 differs from the manifest.
    Sha256,
    /// The file does not parse as MCAP or a message does not decode.
    Unreadable,
    /// Number of samples differs from the manifest.
    SampleCount,
    /// A sample index outside the shard's range or out of order.
    IndexRange,
    /// A sample whose seed or model hash is not the dataset's.
    SampleIdentity,
    /// Per-status count differs from the manifest.
    StatusCount,
    /// The manifest's shard list is inconsistent (overlap, alignment, totals).
    Manifest,
}

impl ProblemKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ProblemKind::MissingFile => "missing file",
            ProblemKind::Size => "size in bytes",
            ProblemKind::Sha256 => "sha256",
            ProblemKind::Unreadable => "unreadable",
            ProblemKind::SampleCount => "sample count",
            ProblemKind::IndexRange => "sample index",
            ProblemKind::SampleIdentity => "sample identity",
            ProblemKind::StatusCount => "status count",
            ProblemKind::Manifest => "manifest",
        }
    }
}

/// One thing wrong with a dataset.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    /// File name in the dataset folder (`manifest.json` for list-level problems).
    pub file: String,
    pub kind: ProblemKind,
    pub expected: String,
    pub got: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.expected.is_empty() {
            write!(f, "{}: {}: {}", self.file, self.kind.as_str(), self.got)
        } else {
            write!(
                f,
                "{}: {}: expected {}, got {}",
                self.file,
                self.kind.as_str(),
                self.expected,
                self.got
            )
        }
    }
}

/// The result of [`verify`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VerifyReport {
    pub dir: PathBuf,
    /// Shards listed in the manifest / read.
    pub shards_listed: usize,
    /// Samples decoded without error.
    pub samples_read: u64,
    pub problems: Vec<Problem>,
    /// Shards of the plan not listed (not generated yet).
    pub missing_shards: Vec<u64>,
    /// `.tmp` files: unfinished, ignored.
    pub unfinished: Vec<String>,
    /// `.mcap` files in the folder that the manifest does not list: ignored.
    pub unlisted: Vec<String>,
}

impl VerifyReport {
    /// No problems in what the manifest lists.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// `is_ok` and every planned shard is there.
    pub fn is_complete(&self) -> bool {
        self.is_ok() && self.missing_shards.is_empty()
    }
}

impl fmt::Display for VerifyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: {} ({} shards, {} samples read, {} problems)",
            self.dir.display(),
            if self.is_ok() { "OK" } else { "FAILED" },
            self.shards_listed,
            self.samples_read,
            self.problems.len()
        )?;
        for p in &self.problems {
            writeln!(f, "  problem: {p}")?;
        }
        if !self.missing_shards.is_empty() {
            writeln!(
                f,
                "  incomplete: {} planned shards not finished yet (first: {})",
                self.missing_shards.len(),
                self.missing_shards[0]
            )?;
        }
        for u in &self.unfinished {
            writeln!(f, "  {u}: unfinished, ignored")?;
        }
        for u in &self.unlisted {
            writeln!(f, "  {u}: not listed in the manifest, ignored")?;
        }
        Ok(())
    }
}

/// Verifies the dataset in `dir`. `Err` only when the manifest cannot be read at all or the
/// folder cannot be listed; everything else is in the report.
pub fn verify(dir: &Path) -> Result<VerifyReport> {
    let manifest = Manifest::open(dir)?;
    let mut report = VerifyReport {
        dir: dir.to_path_buf(),
        shards_listed: manifest.shards.len(),
        samples_read: 0,
        problems: Vec::new(),
        missing_shards: manifest.missing_shards(),
        unfinished: Vec::new(),
        unlisted: Vec::new(),
    };
    for p in manifest.consistency_problems() {
        report.problems.push(Problem {
            file: MANIFEST_FILE.into(),
            kind: ProblemKind::Manifest,
            expected: String::new(),
            got: p,
        });
    }

    let mut names: Vec<String> = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| RecordingsError::io(dir, e))? {
        let entry = entry.map_err(|e| RecordingsError::io(dir, e))?;
        names.push(entry.file_name().to_string_lossy().into_owned());
    }
    names.sort();
    for n in &names {
        if n.ends_with(TMP_SUFFIX) {
            report.unfinished.push(n.clone());
        } else if n.ends_with(".mcap") && !manifest.shards.iter().any(|s| s.file == *n) {
            report.unlisted.push(n.clone());
        }
    }

    for info in &manifest.shards {
        let path = dir.join(&info.file);
        let mut found: Vec<Problem> = Vec::new();
        let mut problem = |kind: ProblemKind, expected: String, got: String| {
            found.push(Problem {
                file: info.file.clone(),
                kind,
                expected,
                got,
            });
        };
        let file = match File::open(&path) {
            Ok(f) => f,
            Err(e) => {
                problem(
                    ProblemKind::MissingFile,
                    String::new(),
                    format!("{}: {e}", path.display()),
                );
                report.problems.extend(found);
                continue;
            }
        };
        let mut reader = ShardReader::new(
            &path,
            HashingReader::new(BufReader::with_capacity(1 << 20, file)),
            false,
        );
        let mut next = info.first_index;
        let mut counts = StatusCounts::default();
        let mut read = 0u64;
        let mut index_problem = false;
        let mut unreadable = false;
        for item in reader.by_ref() {
            match item {
                Ok(meta) => {
                    let s = &meta.sample;
                    if s.index != next && !index_problem {
                        problem(
                            ProblemKind::IndexRange,
                            next.to_string(),
                            s.index.to_string(),
                        );
                        index_problem = true;
                    }
                    if s.index >= info.end_index() && !index_problem {
                        problem(
                            ProblemKind::IndexRange,
                            format!("below {}", info.end_index()),
                            s.index.to_string(),
                        );
                        index_problem = true;
                    }
                    if s.seed != manifest.seed {
                        problem(
                            ProblemKind::SampleIdentity,
                            format!("seed {}", manifest.seed),
                            format!("seed {} in sample {}", s.seed, s.index),
                        );
                    }
                    if !manifest.model_hashes.contains(&s.model_hash) {
                        problem(
                            ProblemKind::SampleIdentity,
                            format!("model hash {}", manifest.model_hashes.join(" or ")),
                            format!("{} in sample {}", s.model_hash, s.index),
                        );
                    }
                    next = s.index + 1;
                    counts.add(s.status);
                    read += 1;
                }
                Err(e) => {
                    problem(
                        ProblemKind::Unreadable,
                        String::new(),
                        format!("after {read} samples: {e}"),
                    );
                    unreadable = true;
                }
            }
        }
        if read != info.count {
            problem(
                ProblemKind::SampleCount,
                info.count.to_string(),
                read.to_string(),
            );
        }
        // (Status counts of a shard that could not be read to its end say nothing new.)
        for status in SampleStatus::ALL.into_iter().filter(|_| !unreadable) {
            if counts.get(status) != info.counts.get(status) {
                problem(
                    ProblemKind::StatusCount,
                    format!("{} {}", info.counts.get(status), status.as_str()),
                    format!("{} {}", counts.get(status), status.as_str()),
                );
            }
        }
        match reader.into_inner().finish() {
            Ok((bytes, sha256)) => {
                if bytes != info.bytes {
                    problem(ProblemKind::Size, info.bytes.to_string(), bytes.to_string());
                }
                if sha256 != info.sha256 {
                    problem(ProblemKind::Sha256, info.sha256.clone(), sha256);
                }
            }
            Err(e) => problem(
                ProblemKind::Unreadable,
                String::new(),
                format!("reading {}: {e}", path.display()),
            ),
        }
        report.samples_read += read;
        report.problems.extend(found);
    }
    Ok(report)
}
