//! ETM-INV training speed on this CPU: `cargo run --release -p facetwin-models --example bench_etm`.
//! Synthetic pairs (23 commands → 21 expression values, a smooth map) of 10,000 and 100,000
//! samples, the default MLP (256, 256), batch 32, 5 epochs each: steps/s and seconds per epoch.
//! `FACETWIN_ADAM=burn` runs it with burn's own Adam instead of the fused step (`adam.rs`).
//! `-- --full` trains to the end instead, as `facetwin train etm-inv` does (at most 200 epochs,
//! early stopping after 15 without improvement) and prints the whole training time.
use std::time::Instant;

use facetwin_models::etm::{self, EtmConfig, FitOptions};

fn main() {
    let cfg = EtmConfig {
        a_dims: 23,
        e_dims: 21,
        m_dims: 0,
        hidden: vec![256, 256],
        lambda_rec: 1.0,
    };
    for n in [10_000usize, 100_000] {
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let a: Vec<Vec<f32>> = (0..n).map(|_| (0..23).map(|_| rnd()).collect()).collect();
        let e: Vec<Vec<f32>> = a
            .iter()
            .map(|a| {
                (0..21)
                    .map(|k| (a[k] - 0.5 * a[(k + 1) % 23]) * a[(k + 2) % 23])
                    .collect()
            })
            .collect();
        let full = std::env::args().any(|a| a == "--full");
        let (epochs, patience) = if full { (200, 15) } else { (5, 0) };
        let t = Instant::now();
        let (_, h) = etm::train_inv(
            &cfg,
            &a,
            &e,
            None,
            &FitOptions {
                epochs,
                batch: 32,
                learning_rate: 1e-3,
                seed: 1,
                patience,
            },
            |_| {},
        )
        .unwrap();
        if full {
            let best = h.iter().map(|x| x.val_loss).fold(f64::INFINITY, f64::min);
            println!(
                "ETM-INV {n} pairs, full training: {:.1} s, {} epochs (early stopping), best val MSE {best:.5}",
                t.elapsed().as_secs_f64(),
                h.len()
            );
            continue;
        }
        let epochs = h.len();
        let secs = t.elapsed().as_secs_f64();
        let steps = (n - n / 10).div_ceil(32) * epochs;
        println!(
            "ETM-INV {n} pairs: {:.1} s per epoch, {:.0} steps/s at batch 32 (final val MSE {:.4})",
            secs / epochs as f64,
            steps as f64 / secs,
            h.last().map_or(f64::NAN, |x| x.val_loss)
        );
    }
}
