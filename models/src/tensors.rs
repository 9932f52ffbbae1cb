//! The backend plumbing every model shares: the compute device, the lock around burn's global
//! random generator (seeded initialisation), rows ↔ tensors, the one seeded
//! shuffle. Its own file so the ETM and the EDM training use it without importing each other.

use burn::prelude::*;

/// The device training and inference run on: the first enabled backend in burn's priority order
/// (GPUs before CPUs; `BURN_DEVICE` overrides), i.e. the flex CPU backend unless facetwin was
/// built with `--features cuda` or `--features wgpu`.
pub fn compute_device() -> Device {
    Device::default()
}

/// burn's devices share one global random generator, which `Device::seed` resets and every
/// parameter initialisation draws from. Seeding and drawing are only reproducible if no other
/// thread seeds or draws in between, so every draw in this crate happens under this lock.
static DEVICE_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Touches every float parameter, so that burn's lazy initialisation (which otherwise draws
/// from the generator at a parameter's first use, e.g. the first forward pass) happens now.
struct Materialise;

impl burn::module::ModuleVisitor for Materialise {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Builds a module with `init` and draws all its random initial parameters, holding the
/// generator's lock and after seeding the generator with `seed` when one is given. Two threads
/// that each seed and build a model therefore get the weights they would get alone. The
/// parameters are drawn in the module's field order, which for our networks is the order their
/// forward pass first reads them in (so the weights equal those of the lazy first-use draws).
pub(crate) fn with_device_rng<M: burn::module::Module>(
    device: &Device,
    seed: Option<u64>,
    init: impl FnOnce() -> M,
) -> M {
    let _guard = DEVICE_RNG
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(seed) = seed {
        device.seed(seed);
    }
    let module = init();
    module.visit(&mut Materialise);
    module
}

/// Rows of one length as a `[rows, len]` tensor, copied straight into one buffer.
pub fn tensor<'a>(
    rows: impl ExactSizeIterator<Item = &'a [f32]> + Clone,
    device: &Device,
) -> Tensor<2> {
    let n = rows.len();
    let d = rows.clone().next().map_or(0, <[f32]>::len);
    let mut flat = Vec::with_capacity(n * d);
    rows.for_each(|r| flat.extend_from_slice(r));
    Tensor::from_data(TensorData::new(flat, [n, d]), device)
}

/// The value of a one-element tensor (NaN if it cannot be read).
pub fn scalar(t: Tensor<1>) -> f64 {
    t.into_data()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .map_or(f64::NAN, f64::from)
}

/// A seeded permutation of `0..n` (Fisher-Yates on an LCG): the one shuffle of this crate and of
/// the commands that split data, so splits are reproducible from the seed alone.
pub fn permutation(n: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let mut s = seed ^ 0xD1B5_4A32_D192_ED03;
    for i in (1..n).rev() {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        idx.swap(i, ((s >> 33) as usize) % (i + 1));
    }
    idx
}
