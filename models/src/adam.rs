//! A fused Adam step on the CPU (`flex`) backend, for the MLPs of [`crate::etm`] and the EDM's
//! training ([`crate::edm_train`]).
//!
//! **Why it exists.** With burn's Adam (`burn-optim` 0.22, `optim/adam.rs`), ETM-INV training
//! (23 → 256 → 256 → 21, ~78 k parameters, batch 32) spent 55 % of its time in burn-flex's
//! element-wise scalar/binary loops against 10 % in the matrix products, and ran slower per step
//! on 100,000 pairs than on 10,000. Two causes, only the second of which mattered:
//!
//! 1. burn's Adam is about a dozen tensor operations per parameter (`m·β₁`, `g·(1−β₁)`, `+`, `g²`,
//!    …, `√v`, `/`, `·lr`, `p −`), each a pass that allocates a new tensor. Fusing them into one
//!    pass (this module, updating the parameter's buffer in place: burn-flex hands a uniquely
//!    owned buffer out of `into_data` and back into `from_data` without a copy) changed almost
//!    nothing on its own: 868 / 499 steps/s against 889 / 558 for burn's (10k / 100k pairs,
//!    noisy, a build running beside it).
//! 2. **Subnormal moments.** A weight into a dead ReLU gets a gradient of exactly 0, so its `m`
//!    decays by β₁ = 0.9 a step and spends ~150 steps in the subnormal range (1e-38 … 1e-45)
//!    before it reaches 0; every SSE operation on a vector holding one costs a microcode assist
//!    of ~100 cycles. After ~1,000 steps 8–17 % of the middle layer's 65,536 `m` values were
//!    subnormal at any time (more as training goes on, hence the slower 100k run). The fused
//!    step flushes a moment to 0 when it falls below `f32::MIN_POSITIVE` (branch-free, the loop
//!    stays vectorised), so each value costs one assist instead of ~150. The parameter change
//!    this drops is below ~1e-30, under `f32` resolution of any weight.
//!
//! Together, `cargo run --release -p facetwin-models --example bench_etm` on this 2-core CPU went
//! from ~890 / ~560 steps/s (burn's Adam, still selectable with `FACETWIN_ADAM=burn`) to
//! ~2,200 / ~2,000 (figures in `models/README.md`, ETM section); the profile is then the matrix
//! products (~55 %) and this loop (~14 %, bound by `sqrtps`/`divps`).
//!
//! **Same maths as burn's Adam** with [`burn::optim::AdamConfig`]'s defaults (β₁ = 0.9,
//! β₂ = 0.999, ε = 1e-5, no AMSGrad, no weight decay, no gradient clipping), in the same `f32`
//! operation order, per parameter with its own step count `t`:
//!
//! ```text
//! m ← β₁·m + (1−β₁)·g            v ← β₂·v + (1−β₂)·g²
//! b = √(1−β₂ᵗ)                   c = b / (1−β₁ᵗ)
//! p ← p − lr · (c·m) / (√v + ε·b)
//! ```
//!
//! (burn's form of the bias correction, with ε scaled by `b`.) Results are bit-identical to
//! burn's Adam except where burn would keep a subnormal moment. It is deterministic: one
//! sequential loop per parameter, no threads. Tests check it against burn's own Adam on
//! the ETM's MLP: step by step in `models/tests/adam.rs`, whole training runs of both objectives in
//! `etm`'s unit tests.
//!
//! **Other backends.** The step reads parameters and gradients to the host, which is free on the
//! CPU backend but a round trip on a GPU; [`TrainOptimizer`] therefore uses it only when the
//! device is burn-flex's and falls back to burn's Adam everywhere else (CUDA, wgpu).

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use crate::error::{ModelsError, Result};

/// burn's `AdamConfig` defaults (`burn-optim` 0.22: `beta_1 = 0.9`, `beta_2 = 0.999`,
/// `epsilon = 1e-5`); the test `defaults_match_burn` keeps them in step.
pub const BETA_1: f32 = 0.9;
pub const BETA_2: f32 = 0.999;
pub const EPSILON: f32 = 1e-5;

/// Adam's per-parameter state: step count and the two moments.
struct Moments {
    time: i32,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// Adam with the update of each parameter fused into one pass over its `f32` data (see the
/// module docs).
#[derive(Default)]
pub struct FusedAdam {
    states: HashMap<ParamId, Moments>,
}

impl FusedAdam {
    pub fn new() -> Self {
        Self::default()
    }

    /// One Adam step on every parameter of `module` that has a gradient in `grads`.
    ///
    /// Errors if a parameter or gradient cannot be read back as `f32` data, or if their sizes
    /// differ; the module is consumed either way (as with burn's `step`).
    pub fn step<M: Module>(&mut self, lr: f64, module: M, grads: GradientsParams) -> Result<M> {
        let mut mapper = Mapper {
            lr: lr as f32,
            states: &mut self.states,
            grads,
            error: None,
        };
        let module = module.map(&mut mapper);
        match mapper.error {
            Some(e) => Err(e),
            None => Ok(module),
        }
    }
}

/// `x`, or 0 where `x` is subnormal (see the module docs: a moment left subnormal costs a
/// microcode assist in every operation on it for ~150 steps; its effect on the parameter is below
/// `f32` resolution). Branch-free, so the loop stays vectorised.
#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

struct Mapper<'a> {
    lr: f32,
    states: &'a mut HashMap<ParamId, Moments>,
    grads: GradientsParams,
    error: Option<ModelsError>,
}

fn bad(what: &'static str, got: String) -> ModelsError {
    ModelsError::BadParams {
        what,
        expected: "f32 parameter and gradient of the same size".into(),
        got,
    }
}

impl Mapper<'_> {
    /// Steps one parameter and returns its new value.
    ///
    /// The parameter is consumed so that its buffer is uniquely owned and `into_data` hands it
    /// over without a copy. On an error its value is gone: the caller puts zeros in its place and
    /// reports the error (the whole module is discarded then).
    fn update<const D: usize>(
        &mut self,
        id: ParamId,
        tensor: Tensor<D>,
        grad: Tensor<D>,
    ) -> Result<Tensor<D>> {
        // The autodiff state the parameter had, put back on the updated value (as burn's own
        // optimisers do, burn-optim's ParameterContext).
        let (device, autodiff, strategy) = (
            tensor.device(),
            tensor.is_autodiff(),
            tensor.gradient_checkpointing_strategy(),
        );
        let (require_grad, distributed) = (tensor.is_require_grad(), tensor.is_distributed());
        let g = grad
            .try_into_data()
            .map_err(|e| bad("Adam gradient", format!("{e:?}")))?;
        let g = g
            .as_slice::<f32>()
            .map_err(|e| bad("Adam gradient", format!("{e:?}")))?;
        let mut p = tensor
            .inner()
            .try_into_data()
            .map_err(|e| bad("Adam parameter", format!("{e:?}")))?;
        let ps = p
            .as_mut_slice::<f32>()
            .map_err(|e| bad("Adam parameter", format!("{e:?}")))?;
        if ps.len() != g.len() {
            return Err(bad(
                "Adam parameter",
                format!("{} values, gradient {}", ps.len(), g.len()),
            ));
        }
        let st = self.states.entry(id).or_insert_with(|| Moments {
            time: 0,
            m: vec![0.0; g.len()],
            v: vec![0.0; g.len()],
        });
        if st.m.len() != g.len() {
            return Err(bad(
                "Adam state",
                format!("{} values, gradient {}", st.m.len(), g.len()),
            ));
        }
        st.time += 1;
        // As burn's AdaptiveMomentum::transform, in f32 and in its order of operations.
        let bc2 = (1.0 - BETA_2.powi(st.time)).sqrt();
        let factor = bc2 / (1.0 - BETA_1.powi(st.time));
        let eps = EPSILON * bc2;
        let (f1, f2, lr) = (1.0 - BETA_1, 1.0 - BETA_2, self.lr);
        for (((p, m), v), &g) in ps
            .iter_mut()
            .zip(st.m.iter_mut())
            .zip(st.v.iter_mut())
            .zip(g)
        {
            *m = flush(*m * BETA_1 + g * f1);
            *v = flush(*v * BETA_2 + (g * g) * f2);
            *p -= (*m * factor) / (v.sqrt() + eps) * lr;
        }
        let mut out = Tensor::<D>::from_data(p, &device.clone().inner());
        if autodiff {
            out = out.autodiff();
        }
        if let Some(strategy) = strategy {
            out = out.with_gradient_checkpointing_strategy(strategy);
        }
        if require_grad {
            out = out.require_grad();
        }
        if distributed {
            out = out.set_distributed(id);
        }
        Ok(out)
    }
}

impl ModuleMapper for Mapper<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let tensor = match (self.error.is_none(), self.grads.remove::<D>(id)) {
            (true, Some(grad)) => {
                let (shape, device) = (tensor.shape(), tensor.device());
                self.update(id, tensor, grad).unwrap_or_else(|e| {
                    self.error = Some(e);
                    Tensor::zeros(shape, &device)
                })
            }
            _ => tensor,
        };
        Param::from_mapped_value(id, tensor, mapper)
    }
}

/// The optimiser of [`crate::etm`]'s training loops: [`FusedAdam`] on the CPU (`flex`) device,
/// burn's own Adam (same defaults) on any other device.
pub enum TrainOptimizer {
    Fused(FusedAdam),
    Burn(ModuleOptimizer),
}

impl TrainOptimizer {
    /// Picks the optimiser for `device` (autodiff or not: device equality ignores autodiff).
    /// `FACETWIN_ADAM=burn` in the environment forces burn's Adam (to compare the two, e.g. with
    /// `bench_etm`).
    pub fn for_device(device: &Device) -> Self {
        let forced_burn = std::env::var_os("FACETWIN_ADAM").is_some_and(|v| v == "burn");
        if *device == Device::flex() && !forced_burn {
            Self::Fused(FusedAdam::new())
        } else {
            Self::Burn(AdamConfig::new().init())
        }
    }

    pub fn step<M: Module>(&mut self, lr: f64, module: M, grads: GradientsParams) -> Result<M> {
        match self {
            Self::Fused(a) => a.step(lr, module, grads),
            Self::Burn(o) => Ok(o.step(lr, module, grads)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_burn() {
        // AdamConfig's fields are private; its serialised form shows them.
        let c = serde_json::to_value(AdamConfig::new()).unwrap();
        assert_eq!(c["beta_1"].as_f64().map(|x| x as f32), Some(BETA_1), "{c}");
        assert_eq!(c["beta_2"].as_f64().map(|x| x as f32), Some(BETA_2), "{c}");
        assert_eq!(
            c["epsilon"].as_f64().map(|x| x as f32),
            Some(EPSILON),
            "{c}"
        );
        assert_eq!(c["amsgrad"], serde_json::json!(false), "{c}");
        assert!(
            c["weight_decay"].is_null() && c["grad_clipping"].is_null(),
            "{c}"
        );
    }
}
