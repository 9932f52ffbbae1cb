//! One arm's per-seed results at one k, and their mean ± sd: what `mod.rs` fills and
//! `report.rs` prints (a module of its own so that neither imports the other).

/// Mean and sample standard deviation.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// One arm's per-seed results at one k.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Cell {
    pub test_mse: Vec<f64>,
    pub chosen_lr: Vec<f64>,
    pub val_mse: Vec<f64>,
}
