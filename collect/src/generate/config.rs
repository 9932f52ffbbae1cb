//! What a collection is asked for: [`GenConfig`] (everything that determines the samples'
//! bytes, stored in the manifest), [`RunOptions`] (what does not: folder, workers, resume, part)
//! and [`ModelSource`] (the twin's model). Shared by the twin's generation and the robot's
//! collection.

use std::path::PathBuf;

use facetwin_sim::SettleOptions;
use serde::{Deserialize, Serialize};

use super::randomise::RandomiseConfig;
use super::sampler::SamplerConfig;
use crate::error::{CollectError, Result};

/// Everything that determines the samples' bytes (stored verbatim in the manifest; `--resume`
/// and `dataset merge` refuse a mismatch).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenConfig {
    pub sampler: SamplerConfig,
    pub image_size_px: u32,
    /// Multisample anti-aliasing of the renderer (0 = off; the model's own default is 4).
    pub antialias_samples: u32,
    pub depth: bool,
    pub skin: bool,
    pub settle_max_steps: usize,
    pub settle_disp_tol_m: f64,
    /// Each sample (of the uniform, sparse and mixture strategies) settles from the shard's
    /// settled neutral face (restored, not settled again),
    /// so its face depends on its command alone; `false` (`--sequential`): from the pose of the
    /// sample before, as a robot collecting without pause. Datasets made before this field
    /// existed were sequential, hence the serde default.
    #[serde(default)]
    pub from_rest: bool,
    /// Samples settled from rest start at the equilibrium an [`facetwin_sim::EquilibriumPredictor`] predicts
    /// for their command (fitted once per model and cached by its hash): the same face within the
    /// settle criterion, in about half the steps (`--no-warm-start` to step from the neutral
    /// face itself). Used only when one model serves every shard (no `stiffness`/`anchors`
    /// randomisation). Off for datasets made before this field existed.
    #[serde(default)]
    pub warm_start: bool,
    pub randomise: RandomiseConfig,
    /// Hash of the nominal model (or of the given MJCF file; or of the bus calibration for a real
    /// collection). Filled in by the twin's and the robot's `run`; callers leave it empty.
    pub model: String,
}

impl GenConfig {
    /// The settle every sample (and the predictor's fit) uses.
    pub fn settle_opts(&self) -> SettleOptions {
        SettleOptions {
            max_steps: self.settle_max_steps,
            disp_tol_m: self.settle_disp_tol_m,
            ..SettleOptions::default()
        }
    }

    /// The default facial dataset the experiments generate (`experiment paper`, `experiment
    /// sim2real`): default sampler, no anti-aliasing, no depth or skin, each sample settled from
    /// rest with the warm start, no randomisation.
    pub fn plain(image_size_px: u32, settle_max_steps: usize) -> Self {
        Self {
            sampler: SamplerConfig::default(),
            image_size_px,
            antialias_samples: 0,
            depth: false,
            skin: false,
            settle_max_steps,
            from_rest: true,
            warm_start: true,
            settle_disp_tol_m: facetwin_sim::SettleOptions::default().disp_tol_m,
            randomise: RandomiseConfig::default(),
            model: String::new(),
        }
    }
}

/// Where the model comes from.
pub enum ModelSource {
    /// Boxed: a description is large next to a path.
    Description(Box<facetwin_mjcf::Description>),
    Xml(PathBuf),
}

/// The options of one run that do not change the data.
pub struct RunOptions {
    pub out: PathBuf,
    pub workers: usize,
    pub resume: bool,
    pub force: bool,
    /// This process does shards `k % n == part` of `n`.
    pub partition: (u64, u64),
    pub rerun: Option<facetwin_recordings::rerun_log::RerunSink>,
    pub cache_dir: PathBuf,
}

/// Parses `--shard K/N` or `--shard N` (index from the cluster's environment).
pub fn parse_partition(s: Option<&str>) -> Result<(u64, u64)> {
    let Some(s) = s else { return Ok((0, 1)) };
    // One number of the argument; `what` says which, should it not be one.
    let number = |text: &str, what: &'static str| {
        text.trim()
            .parse::<u64>()
            .map_err(|source| CollectError::ShardNotANumber {
                arg: s.to_string(),
                what,
                source,
            })
    };
    let (k, n) = match s.split_once('/') {
        Some((k, n)) => (
            number(k, "K in K/N is not a number")?,
            number(n, "N in K/N is not a number")?,
        ),
        None => {
            let n = number(s, "expected K/N or N")?;
            let from_env = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"]
                .iter()
                .find_map(|v| std::env::var(v).ok().map(|x| (*v, x)));
            let Some((var, val)) = from_env else {
                return Err(CollectError::NoShardIndex { arg: s.to_string() });
            };
            (
                val.trim()
                    .parse::<u64>()
                    .map_err(|source| CollectError::ShardIndexNotANumber {
                        var,
                        value: val.clone(),
                        source,
                    })?,
                n,
            )
        }
    };
    if n == 0 || k >= n {
        return Err(CollectError::BadPartition {
            arg: s.to_string(),
            k,
            n,
        });
    }
    Ok((k, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_parsing() {
        assert_eq!(parse_partition(None).unwrap(), (0, 1));
        assert_eq!(parse_partition(Some("2/5")).unwrap(), (2, 5));
        assert!(
            parse_partition(Some("5/5"))
                .unwrap_err()
                .to_string()
                .contains("0 <= K < N")
        );
        assert!(parse_partition(Some("a/5")).is_err());
    }
}
