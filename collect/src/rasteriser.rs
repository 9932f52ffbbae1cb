//! How many threads Mesa's llvmpipe may rasterise on, chosen from the number of render workers.
//!
//! On a machine without a GPU the offscreen renderer is llvmpipe, which by default rasterises every
//! frame on a pool of its own threads, one per core, for every GL context. `generate` already runs
//! one worker per core, each with its own context, so those pools only take cores away from the
//! other workers' physics: measured on this project's 2-core machine (5 alternating runs of
//! `generate --samples 400 --workers 2`), 5.47 s against 5.87 s wall, the settle's time per sample
//! 16.1 against 18.4 ms. When the workers fill the cores, facetwin therefore asks llvmpipe to
//! rasterise in the calling thread (`LP_NUM_THREADS=0`). The pixels are the same
//! (`tests/generate.rs::rasteriser_threads_do_not_change_the_dataset`). Other drivers ignore the
//! variable, and a value the user set wins.

/// The environment variable llvmpipe reads when its screen is created (before the first render).
pub const LLVMPIPE_THREADS_VAR: &str = "LP_NUM_THREADS";

/// Whether llvmpipe should rasterise in the calling thread: when `workers` render at once on
/// `cores` cores and the user has not chosen (`user_value` is the variable's current value).
pub fn rasterise_in_caller(workers: usize, cores: usize, user_value: Option<&str>) -> bool {
    user_value.is_none() && workers >= cores
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_when_the_workers_fill_the_cores_and_the_user_did_not_choose() {
        assert!(rasterise_in_caller(2, 2, None));
        assert!(rasterise_in_caller(4, 2, None));
        assert!(
            !rasterise_in_caller(1, 2, None),
            "one worker leaves a core to llvmpipe"
        );
        assert!(
            !rasterise_in_caller(2, 2, Some("2")),
            "the user's value wins"
        );
    }
}
