//! Per-input refinement of an ETM command through the frozen ETM-INV.
//!
//! The ETM is an amortised inverse: one network answers every `e`, trained on
//! `L_com + λ·L_rec`. For one input it stops short of the best command ETM-INV knows of. Measured
//! on the 140 validation prototypes with the EDM checked in before the refinement existed, the
//! ETM's commands left `‖ETM-INV(a) − e‖²` at 0.0066 per component where a per-face search from
//! seven starts reached 0.0054, and the accuracy ETM-INV predicted for the imitations rose from
//! 61 % to 72 %.
//!
//! [`refine`] starts at the ETM's command and takes Adam steps on `L_rec(a) = ‖ETM-INV(a) − e‖²`
//! alone, each projected back onto the command box `[0, 1]ⁿ`. It is only as good as ETM-INV
//! where the steps go: ETM-INV trained on commands that cover the box (`generate --strategy
//! sparse --sparse-max-active 23`) predicted the twin's refined faces to 0.0002 per component.
//! The network runs here in plain `f32` loops, one command at a time (a 23-256-256-21 MLP's
//! forward and input-gradient pass is about 0.15 M multiply-adds): 25 steps took 1.9 ms per frame
//! in `facetwin imitate`, against 0.08 ms for the ETM alone.
//!
//! Deterministic: the same weights, start and target give the same bytes.

use crate::etm::DenseLayer;

/// How many steps and how large.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineOptions {
    /// Adam steps (0 = the ETM's command unchanged).
    pub steps: usize,
    /// Adam's learning rate, in command units (commands live in `[0, 1]`).
    pub learning_rate: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            steps: 0,
            learning_rate: 0.03,
        }
    }
}

/// Each layer's pre-activation and the network's output for input `a` (ReLU between layers,
/// linear out).
fn forward_layers(net: &[DenseLayer], a: &[f32]) -> (Vec<Vec<f32>>, Vec<f32>) {
    let mut pre: Vec<Vec<f32>> = Vec::with_capacity(net.len());
    let mut x: Vec<f32> = a.to_vec();
    for (k, l) in net.iter().enumerate() {
        let mut z = l.bias.clone();
        for (i, xi) in x.iter().enumerate().take(l.n_in) {
            if *xi != 0.0 {
                let row = &l.weight[i * l.n_out..(i + 1) * l.n_out];
                for (zj, wij) in z.iter_mut().zip(row) {
                    *zj += xi * wij;
                }
            }
        }
        x = if k + 1 < net.len() {
            z.iter().map(|v| v.max(0.0)).collect()
        } else {
            z.clone()
        };
        pre.push(z);
    }
    (pre, x)
}

/// The network's output for input `a`.
pub fn forward(net: &[DenseLayer], a: &[f32]) -> Vec<f32> {
    forward_layers(net, a).1
}

/// `‖net(a) − target‖²` and its gradient with respect to `a` (ReLU between layers, linear out).
pub fn loss_and_gradient(net: &[DenseLayer], a: &[f32], target: &[f32]) -> (f64, Vec<f32>) {
    let (pre, x) = forward_layers(net, a);
    let mut loss = 0.0f64;
    let mut g: Vec<f32> = x
        .iter()
        .zip(target)
        .map(|(y, t)| {
            let r = y - t;
            loss += f64::from(r) * f64::from(r);
            2.0 * r
        })
        .collect();
    // Backward.
    for (k, l) in net.iter().enumerate().rev() {
        if k + 1 < net.len() {
            for (gj, zj) in g.iter_mut().zip(&pre[k]) {
                if *zj <= 0.0 {
                    *gj = 0.0;
                }
            }
        }
        let mut gx = vec![0.0f32; l.n_in];
        for (i, gxi) in gx.iter_mut().enumerate() {
            let row = &l.weight[i * l.n_out..(i + 1) * l.n_out];
            *gxi = row.iter().zip(&g).map(|(w, gj)| w * gj).sum();
        }
        g = gx;
    }
    (loss, g)
}

/// The command after `opts.steps` projected Adam steps on `‖net(a) − target‖²` from `start`
/// (clamped into `[0, 1]` first). Returns the last iterate: with Adam's small steps the loss
/// settles within a few dozen steps, and the last iterate is what the step count was chosen on.
pub fn refine(net: &[DenseLayer], start: &[f32], target: &[f32], opts: &RefineOptions) -> Vec<f32> {
    let mut a: Vec<f32> = start.iter().map(|x| x.clamp(0.0, 1.0)).collect();
    let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
    let mut m = vec![0.0f64; a.len()];
    let mut v = vec![0.0f64; a.len()];
    for t in 1..=opts.steps {
        let (_, g) = loss_and_gradient(net, &a, target);
        let (c1, c2) = (1.0 - b1.powi(t as i32), 1.0 - b2.powi(t as i32));
        for ((ai, gi), (mi, vi)) in a.iter_mut().zip(&g).zip(m.iter_mut().zip(v.iter_mut())) {
            let gi = f64::from(*gi);
            *mi = b1 * *mi + (1.0 - b1) * gi;
            *vi = b2 * *vi + (1.0 - b2) * gi * gi;
            let step = opts.learning_rate * (*mi / c1) / ((*vi / c2).sqrt() + eps);
            *ai = (f64::from(*ai) - step).clamp(0.0, 1.0) as f32;
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2-3-1 ReLU net with known weights.
    fn net() -> Vec<DenseLayer> {
        vec![
            DenseLayer {
                n_in: 2,
                n_out: 3,
                weight: vec![1.0, -0.5, 0.3, 0.2, 0.8, -1.0],
                bias: vec![0.1, 0.0, 0.2],
            },
            DenseLayer {
                n_in: 3,
                n_out: 1,
                weight: vec![0.7, -1.2, 0.5],
                bias: vec![0.05],
            },
        ]
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let (a, t) = ([0.4f32, 0.7], [0.3f32]);
        let (_, g) = loss_and_gradient(&net(), &a, &t);
        for i in 0..2 {
            let h = 1e-3f32;
            let (mut p, mut q) = (a, a);
            p[i] += h;
            q[i] -= h;
            let fd = (loss_and_gradient(&net(), &p, &t).0 - loss_and_gradient(&net(), &q, &t).0)
                / (2.0 * f64::from(h));
            assert!((fd - f64::from(g[i])).abs() < 1e-3, "{i}: {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn refinement_lowers_the_loss_and_keeps_commands_in_the_box() {
        let (start, t) = ([0.9f32, 0.1], [0.6f32]);
        let before = loss_and_gradient(&net(), &start, &t).0;
        let opts = RefineOptions {
            steps: 200,
            learning_rate: 0.03,
        };
        let a = refine(&net(), &start, &t, &opts);
        let after = loss_and_gradient(&net(), &a, &t).0;
        assert!(after < 0.01 * before, "{before} -> {after}");
        assert!(a.iter().all(|x| (0.0..=1.0).contains(x)), "{a:?}");
        // A target out of reach drives the command to the box's face, not past it.
        let far = refine(&net(), &start, &[-10.0], &opts);
        assert!(far.iter().all(|x| (0.0..=1.0).contains(x)), "{far:?}");
        assert!(far.iter().any(|x| *x == 0.0 || *x == 1.0), "{far:?}");
    }

    #[test]
    fn zero_steps_return_the_clamped_start_and_runs_repeat_bit_for_bit() {
        let opts = RefineOptions::default();
        assert_eq!(
            refine(&net(), &[1.3, -0.2], &[0.0], &opts),
            vec![1.0f32, 0.0]
        );
        let opts = RefineOptions {
            steps: 37,
            learning_rate: 0.03,
        };
        let a = refine(&net(), &[0.2, 0.5], &[0.4], &opts);
        let b = refine(&net(), &[0.2, 0.5], &[0.4], &opts);
        assert_eq!(a, b);
    }
}

#[cfg(test)]
mod burn_agreement {
    use super::{forward, loss_and_gradient};
    use crate::etm::{Mlp, predict};
    use crate::tensors::compute_device;

    #[test]
    fn the_plain_network_computes_what_burn_computes() {
        let mlp = Mlp::new(&[5, 16, 16, 3], &compute_device());
        let net = mlp.dense_layers().unwrap();
        let x = vec![0.1f32, 0.9, 0.4, 0.0, 0.7];
        let y = predict(&mlp, std::slice::from_ref(&x), false).remove(0);
        let ours = forward(&net, &x);
        assert_eq!(ours.len(), y.len());
        for (a, b) in ours.iter().zip(&y) {
            assert!((a - b).abs() < 1e-5 * b.abs().max(1.0), "{ours:?} vs {y:?}");
        }
        // With a zero target the loss is the squared norm of the output.
        let (loss, _) = loss_and_gradient(&net, &x, &[0.0; 3]);
        let want: f64 = y.iter().map(|v| f64::from(*v) * f64::from(*v)).sum();
        assert!(
            (loss - want).abs() < 1e-5 * want.max(1.0),
            "{loss} vs {want}"
        );
    }
}
