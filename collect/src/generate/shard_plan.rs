//! Which shards a run still has to write: the output folder checked (and emptied for
//! `--force`), the dataset's manifest (resumed when the folder holds one, created otherwise) and
//! this part's unfinished shards. Shared by the twin's generation and the serial-bus collection,
//! so both resume and partition the same way.

use std::path::Path;

use facetwin_recordings::{DatasetSpec, Manifest};

use super::config::RunOptions;
use crate::error::{CollectError, Result};

/// Refuses zero samples or a zero shard size, before anything is written.
pub fn check_counts(samples: u64, shard_size: u64) -> Result<()> {
    if samples == 0 {
        return Err(CollectError::AtLeastOne {
            option: "--samples",
        });
    }
    if shard_size == 0 {
        return Err(CollectError::AtLeastOne {
            option: "--shard-size",
        });
    }
    Ok(())
}

/// The manifest, this part's unfinished shards (`shard % parts == part`) and their sample count.
pub struct ShardPlan {
    pub manifest: Manifest,
    pub todo: Vec<u64>,
    pub todo_samples: u64,
}

/// Opens or creates the manifest of `out` for `spec`, and lists what part `part` of `parts` has left.
pub fn plan(out: &Path, spec: DatasetSpec, (part, parts): (u64, u64)) -> Result<ShardPlan> {
    let manifest = if facetwin_recordings::manifest::manifest_path(out).exists() {
        Manifest::resume(out, &spec)?
    } else {
        Manifest::create(out, spec)?
    };
    let todo: Vec<u64> = manifest
        .missing_shards()
        .into_iter()
        .filter(|k| k % parts == part)
        .collect();
    let todo_samples = todo
        .iter()
        .map(|&k| manifest.shard_range(k).end - manifest.shard_range(k).start)
        .sum();
    Ok(ShardPlan {
        manifest,
        todo,
        todo_samples,
    })
}

/// Makes the output folder and checks it is writable; with `--force` removes a dataset in it,
/// without `--resume` refuses one.
pub fn prepare_out_dir(opts: &RunOptions) -> Result<()> {
    let dir = &opts.out;
    std::fs::create_dir_all(dir).map_err(CollectError::io("cannot create output folder", dir))?;
    let probe = dir.join(".facetwin-write-probe");
    std::fs::write(&probe, b"").map_err(|source| CollectError::NotWritable {
        path: dir.clone(),
        source,
    })?;
    let _ = std::fs::remove_file(&probe);
    let manifest = facetwin_recordings::manifest::manifest_path(dir);
    if manifest.exists() && opts.force {
        for e in std::fs::read_dir(dir).map_err(CollectError::io("cannot list", dir))? {
            let p = e.map_err(CollectError::io("cannot list", dir))?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name == "manifest.json"
                || (name.starts_with("shard-")
                    && (name.ends_with(".mcap") || name.ends_with(".tmp")))
            {
                std::fs::remove_file(&p).map_err(CollectError::io("--force: cannot remove", &p))?;
            }
        }
    } else if manifest.exists() && !opts.resume {
        let m = Manifest::open(dir)?;
        return Err(CollectError::AlreadyHoldsDataset {
            dir: dir.clone(),
            finished_shards: m.shards.len(),
            total_shards: m.shard_count(),
        });
    }
    Ok(())
}
