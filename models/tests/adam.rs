//! The fused Adam step ([`facetwin_models::adam::FusedAdam`]) against burn's own Adam, step by step
//! on a small MLP (the ETM's [`Mlp`]), and parameters that stay trainable after a fused step. Here
//! rather than in `adam.rs`' unit tests so that `adam.rs` does not import `etm.rs`, which imports it.

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use facetwin_models::adam::FusedAdam;
use facetwin_models::etm::Mlp;

fn batch(step: usize, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..rows * cols)
        .map(|i| (((i * 7 + step * 13) % 17) as f32 / 17.0 - 0.4) * 1.5)
        .collect();
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

fn weights(m: &Mlp) -> Vec<Vec<f32>> {
    let mut out = Vec::new();
    struct Collect<'a>(&'a mut Vec<Vec<f32>>);
    impl burn::module::ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0
                .push(p.val().into_data().try_to_vec::<f32>().unwrap());
        }
    }
    m.visit(&mut Collect(&mut out));
    out
}

/// The fused step follows burn's Adam on a small MLP for several steps (learning rate large
/// enough that a wrong moment, bias correction or ε would show).
#[test]
fn fused_adam_matches_burn_adam() {
    let ad = Device::flex().autodiff();
    let start = Mlp::seeded(&[5, 16, 16, 3], 5, &ad);
    let init = weights(&start);
    let (mut a, mut b) = (start.clone(), start);
    let mut fused = FusedAdam::new();
    let mut burn_adam = AdamConfig::new().init();
    for step in 0..8 {
        let (x, y) = (batch(step, 9, 5, &ad), batch(step + 100, 9, 3, &ad));
        let la = (a.forward(x.clone(), false) - y.clone())
            .powi_scalar(2)
            .mean();
        let ga = GradientsParams::from_grads(la.backward(), &a);
        a = fused.step(0.01, a, ga).unwrap();
        let lb = (b.forward(x, false) - y).powi_scalar(2).mean();
        let gb = GradientsParams::from_grads(lb.backward(), &b);
        b = burn_adam.step(0.01, b, gb);
    }
    let (wa, wb) = (weights(&a), weights(&b));
    assert_eq!(wa.len(), 6);
    for (pa, pb) in wa.iter().zip(&wb) {
        assert_eq!(pa.len(), pb.len());
        for (x, y) in pa.iter().zip(pb) {
            assert!((x - y).abs() <= 1e-5, "fused {x} vs burn {y}");
        }
    }
    // And the parameters did move (the comparison is not between two untouched models).
    let moved = wa
        .iter()
        .zip(&init)
        .flat_map(|(pa, p0)| pa.iter().zip(p0).map(|(x, y)| (x - y).abs()))
        .fold(0.0f32, f32::max);
    assert!(moved > 0.01, "parameters moved by at most {moved}");
}

/// Parameters keep requiring gradients after a fused step, so training goes on.
#[test]
fn fused_step_keeps_parameters_trainable() {
    let ad = Device::flex().autodiff();
    let mut m = Mlp::new(&[4, 8, 2], &ad);
    let mut opt = FusedAdam::new();
    for step in 0..3 {
        let l = (m.forward(batch(step, 6, 4, &ad), false) - batch(step, 6, 2, &ad))
            .powi_scalar(2)
            .mean();
        let g = GradientsParams::from_grads(l.backward(), &m);
        assert_eq!(g.len(), 4, "step {step}: every parameter has a gradient");
        m = opt.step(1e-3, m, g).unwrap();
    }
}
