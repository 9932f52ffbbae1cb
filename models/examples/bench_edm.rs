//! EDM speed on this CPU (burn, flex backend): `cargo run --release -p facetwin-models --example bench_edm`.
//! Inference per image (batch 1) and throughput (batch 32) for the configurations the README
//! reports, and training images/s (forward + backward + Adam step) at batch 32.
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use facetwin_models::edm::{DiffLandmarks, Edm, EdmConfig, landmark_loss};
use facetwin_models::embedded;

fn cfg(depth: usize, width: usize, size: usize) -> EdmConfig {
    EdmConfig {
        depth,
        width,
        image_size: size,
        expr_dims: 20,
        shape_dims: 20,
        lambda_expression: 1e-3,
        lambda_shape: 1e-3,
        lambda_jaw: 1e-3,
    }
}

fn main() {
    let device = Device::flex();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("burn 0.22 flex backend, {threads} threads");
    for (depth, width, size) in [(18, 16, 64), (18, 64, 128), (50, 64, 224)] {
        let c = cfg(depth, width, size);
        let model = Edm::new(&c, &device);
        let one = Tensor::<4>::ones([1, 3, size, size], &device) * 0.5;
        let _ = model.forward(one.clone(), &c).expression.into_data();
        let runs = if depth == 50 { 5 } else { 20 };
        let t = Instant::now();
        for _ in 0..runs {
            let _ = model.forward(one.clone(), &c).expression.into_data();
        }
        let per = t.elapsed().as_secs_f64() * 1e3 / runs as f64;
        let batch = Tensor::<4>::ones([32, 3, size, size], &device) * 0.5;
        let t = Instant::now();
        let _ = model.forward(batch, &c).expression.into_data();
        let ips = 32.0 / t.elapsed().as_secs_f64();
        println!(
            "ResNet-{depth} width {width} at {size}x{size}: inference {per:.1} ms/image (batch 1, {:.1} images/s), {ips:.1} images/s (batch 32)",
            1e3 / per
        );
    }
    let c = cfg(18, 16, 64);
    let ad = device.clone().autodiff();
    let mut model = Edm::new(&c, &ad);
    let lm = DiffLandmarks::new(&embedded(), &ad);
    // The optimiser `train edm` uses (the fused step on the CPU backend).
    let mut optim = facetwin_models::adam::TrainOptimizer::for_device(&ad);
    let x = Tensor::<4>::ones([32, 3, 64, 64], &ad) * 0.5;
    let target = Tensor::<3>::ones([32, 68, 2], &ad) * 0.5
        + Tensor::<3>::random(
            [32, 68, 2],
            burn::tensor::Distribution::Uniform(-0.2, 0.2),
            &ad,
        );
    let vis = Tensor::<2>::ones([32, 68], &ad);
    let steps = 10;
    let mut t = Instant::now();
    for s in 0..=steps {
        if s == 1 {
            t = Instant::now();
        }
        let out = model.forward(x.clone(), &c);
        let (loss, _) = landmark_loss(&out, &lm, target.clone(), vis.clone(), &c);
        let g = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, g).expect("Adam step");
    }
    println!(
        "training ResNet-18 width 16 at 64x64, batch 32: {:.1} images/s ({:.1} steps/s)",
        32.0 * steps as f64 / t.elapsed().as_secs_f64(),
        steps as f64 / t.elapsed().as_secs_f64()
    );
}
