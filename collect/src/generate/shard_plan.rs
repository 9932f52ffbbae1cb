//! Which shards a run still has to write: the dataset's manifest (resumed when the folder holds
//! one, created otherwise) and this part's unfinished shards. Shared by the twin's generation and
//! the serial-bus collection, so both resume and partition the same way.

use std::path::Path;

use facetwin_recordings::{DatasetSpec, Manifest};

use crate::error::Result;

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
