//! Crash-safe file writing and hashing helpers.
//!
//! The rule everywhere: write `<name>.tmp`, `fsync` it, rename it to `<name>`, `fsync` the
//! folder. A reader never opens a `.tmp` file, so a process killed at any moment leaves either
//! the old file, the new one, or a stray `.tmp` that `verify` reports as unfinished.

use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::{RecordingsError, Result};

/// Suffix of files being written.
pub const TMP_SUFFIX: &str = ".tmp";

pub fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(TMP_SUFFIX);
    PathBuf::from(s)
}

/// `fsync` of a folder, so a rename inside it is durable.
pub fn fsync_dir(dir: &Path) -> Result<()> {
    let d = File::open(dir).map_err(|e| RecordingsError::io(dir, e))?;
    d.sync_all().map_err(|e| RecordingsError::io(dir, e))
}

/// The folder a path is in (`.` for a bare file name).
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Renames a finished `.tmp` into place and makes the rename durable.
pub fn commit_tmp(tmp: &Path, path: &Path) -> Result<()> {
    fs::rename(tmp, path).map_err(|e| RecordingsError::io(path, e))?;
    fsync_dir(&parent_dir(path))
}

/// Writes `bytes` to `path` atomically (tmp + fsync + rename + fsync of the folder).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_path(path);
    let mut f = File::create(&tmp).map_err(|e| RecordingsError::io(&tmp, e))?;
    f.write_all(bytes)
        .map_err(|e| RecordingsError::io(&tmp, e))?;
    f.sync_all().map_err(|e| RecordingsError::io(&tmp, e))?;
    drop(f);
    commit_tmp(&tmp, path)
}

pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// A reader that hashes and counts what passes through it.
pub struct HashingReader<R> {
    inner: R,
    hasher: Sha256,
    bytes: u64,
}

impl<R: Read> HashingReader<R> {
    pub fn new(inner: R) -> Self {
        HashingReader {
            inner,
            hasher: Sha256::new(),
            bytes: 0,
        }
    }

    /// Reads the rest of the stream and returns (bytes, sha256 hex) of all of it.
    pub fn finish(mut self) -> io::Result<(u64, String)> {
        io::copy(&mut self, &mut io::sink())?;
        Ok((self.bytes, hex(&self.hasher.finalize())))
    }
}

impl<R: Read> Read for HashingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }
}

/// (bytes, sha256 hex) of a file.
pub fn hash_file(path: &Path) -> Result<(u64, String)> {
    let f = File::open(path).map_err(|e| RecordingsError::io(path, e))?;
    HashingReader::new(io::BufReader::new(f))
        .finish()
        .map_err(|e| RecordingsError::io(path, e))
}
