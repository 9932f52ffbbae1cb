//! Reading a dataset back: samples in index order across shards.
//!
//! [`Dataset::open`] reads the manifest; [`Dataset::samples`] streams full [`Sample`]s (image,
//! depth, skin included) shard by shard in `first_index` order, and
//! [`Dataset::metadata`] streams only what `/facetwin/sample` holds (command, positions,
//! landmarks, status, camera, randomisation: everything but image, depth and skin) for training
//! code that needs no pixels; it skips decoding every other message. Both take a
//! [`StatusFilter`].
//!
//! Shards are read with `mcap::io::MessageReader` (memory bounded by one chunk, chunk and data
//! section CRCs checked). Each shard's samples must be exactly its manifest range, in order;
//! anything else is an error naming the file. Only shards listed in the manifest are read, so a
//! `.tmp` (unfinished) file is never seen. Integrity against the recorded SHA-256 is
//! [`crate::verify()`]'s job, not the reader's.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::codec::{Assembler, SampleMeta};
use crate::error::{RecordingsError, Result};
use crate::manifest::{Manifest, ShardInfo};
use crate::sample::{Sample, SampleStatus};

/// Which samples to yield.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum StatusFilter {
    #[default]
    All,
    Only(SampleStatus),
    AnyOf(Vec<SampleStatus>),
}

impl StatusFilter {
    pub fn accepts(&self, status: SampleStatus) -> bool {
        match self {
            StatusFilter::All => true,
            StatusFilter::Only(s) => *s == status,
            StatusFilter::AnyOf(v) => v.contains(&status),
        }
    }

    /// `all`, or a status name (`ok`, `diverged`, `not_settled`), or several joined by commas.
    pub fn parse(s: &str) -> Option<StatusFilter> {
        if s == "all" {
            return Some(StatusFilter::All);
        }
        let v: Option<Vec<SampleStatus>> = s
            .split(',')
            .map(|p| SampleStatus::parse(p.trim()))
            .collect();
        let v = v?;
        Some(if v.len() == 1 {
            StatusFilter::Only(v[0])
        } else {
            StatusFilter::AnyOf(v)
        })
    }
}

impl From<SampleStatus> for StatusFilter {
    fn from(s: SampleStatus) -> Self {
        StatusFilter::Only(s)
    }
}

fn reader_options() -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        // Check a chunk's CRC before yielding any of its messages (chunks are a few MiB).
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true)
}

/// The samples of one shard file, in file order, from any byte source.
pub struct ShardReader<R: Read> {
    path: PathBuf,
    messages: mcap::io::MessageReader<R>,
    asm: Assembler,
    done: bool,
}

impl<R: Read> ShardReader<R> {
    /// `path` is only used in error messages; `meta_only` skips image, depth and skin.
    pub fn new(path: &Path, source: R, meta_only: bool) -> Self {
        ShardReader {
            path: path.to_path_buf(),
            messages: mcap::io::MessageReader::new_with_options(source, reader_options()),
            asm: Assembler::new(path, meta_only),
            done: false,
        }
    }

    pub fn into_inner(self) -> R {
        self.messages.into_inner()
    }
}

impl ShardReader<BufReader<File>> {
    pub fn open(path: &Path, meta_only: bool) -> Result<Self> {
        let f = File::open(path).map_err(|e| RecordingsError::io(path, e))?;
        Ok(ShardReader::new(
            path,
            BufReader::with_capacity(1 << 20, f),
            meta_only,
        ))
    }
}

impl<R: Read> Iterator for ShardReader<R> {
    type Item = Result<SampleMeta>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.messages.next() {
                Some(Ok(msg)) => {
                    let schema = msg.channel.schema.as_ref().map(|s| s.name.as_str());
                    match self.asm.push(
                        &msg.channel.topic,
                        schema,
                        msg.sequence,
                        msg.log_time,
                        &msg.data,
                    ) {
                        Ok(Some(meta)) => return Some(Ok(meta)),
                        Ok(None) => {}
                        Err(e) => {
                            self.done = true;
                            return Some(Err(e));
                        }
                    }
                }
                Some(Err(e)) => {
                    self.done = true;
                    return Some(Err(RecordingsError::mcap(&self.path, e)));
                }
                None => {
                    self.done = true;
                    return self.asm.finish().transpose();
                }
            }
        }
        None
    }
}

/// A dataset folder opened for reading.
#[derive(Clone, Debug)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
}

impl Dataset {
    pub fn open(dir: &Path) -> Result<Dataset> {
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest: Manifest::open(dir)?,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Samples in finished shards (all statuses).
    pub fn len(&self) -> u64 {
        self.manifest.finished_samples()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Full samples in index order.
    pub fn samples(&self, filter: StatusFilter) -> Samples {
        Samples(DatasetIter::new(self, filter, false))
    }

    /// Samples without image, depth and skin (see [`SampleMeta`]), in index order.
    pub fn metadata(&self, filter: StatusFilter) -> MetadataIter {
        MetadataIter(DatasetIter::new(self, filter, true))
    }
}

/// Iterator of [`Dataset::samples`].
pub struct Samples(DatasetIter);

impl Iterator for Samples {
    type Item = Result<Sample>;
    fn next(&mut self) -> Option<Self::Item> {
        self.0.next().map(|r| r.map(|m| m.sample))
    }
}

/// Iterator of [`Dataset::metadata`].
pub struct MetadataIter(DatasetIter);

impl Iterator for MetadataIter {
    type Item = Result<SampleMeta>;
    fn next(&mut self) -> Option<Self::Item> {
        self.0.next()
    }
}

struct Current {
    info: ShardInfo,
    path: PathBuf,
    reader: ShardReader<BufReader<File>>,
    next: u64,
}

struct DatasetIter {
    dir: PathBuf,
    shards: VecDeque<ShardInfo>,
    current: Option<Current>,
    filter: StatusFilter,
    meta_only: bool,
    failed: bool,
}

impl DatasetIter {
    fn new(ds: &Dataset, filter: StatusFilter, meta_only: bool) -> Self {
        let mut shards: Vec<ShardInfo> = ds.manifest.shards.clone();
        shards.sort_by_key(|s| s.first_index);
        DatasetIter {
            dir: ds.dir.clone(),
            shards: shards.into(),
            current: None,
            filter,
            meta_only,
            failed: false,
        }
    }

    fn step(&mut self) -> Result<Option<SampleMeta>> {
        loop {
            let cur = match self.current.as_mut() {
                Some(c) => c,
                None => {
                    let Some(info) = self.shards.pop_front() else {
                        return Ok(None);
                    };
                    let path = self.dir.join(&info.file);
                    let reader = ShardReader::open(&path, self.meta_only)?;
                    self.current.insert(Current {
                        next: info.first_index,
                        info,
                        path,
                        reader,
                    })
                }
            };
            match cur.reader.next() {
                Some(Ok(meta)) => {
                    let index = meta.sample.index;
                    if index != cur.next || index >= cur.info.end_index() {
                        return Err(RecordingsError::Shard {
                            path: cur.path.clone(),
                            what: format!(
                                "sample index (shard holds {}..{})",
                                cur.info.first_index,
                                cur.info.end_index()
                            ),
                            expected: cur.next.to_string(),
                            got: index.to_string(),
                        });
                    }
                    cur.next += 1;
                    if self.filter.accepts(meta.sample.status) {
                        return Ok(Some(meta));
                    }
                }
                Some(Err(e)) => return Err(e),
                None => {
                    if cur.next != cur.info.end_index() {
                        return Err(RecordingsError::Shard {
                            path: cur.path.clone(),
                            what: "sample count".into(),
                            expected: cur.info.count.to_string(),
                            got: (cur.next - cur.info.first_index).to_string(),
                        });
                    }
                    self.current = None;
                }
            }
        }
    }
}

impl Iterator for DatasetIter {
    type Item = Result<SampleMeta>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.step() {
            Ok(v) => v.map(Ok),
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}
