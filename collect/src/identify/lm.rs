//! One Levenberg-Marquardt step from a Jacobian given column by column:
//! `(JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr`, solved by Cholesky (Marquardt's scaling makes the damping
//! unit-free, so metres, radians and log-scales share one λ).

/// The step `δ`, or `None` when the damped normal matrix is not positive definite.
pub fn step(cols: &[Vec<f64>], r: &[f64], lambda: f64) -> Option<Vec<f64>> {
    let n = cols.len();
    let mut a = vec![0.0; n * n];
    let mut g = vec![0.0; n];
    for i in 0..n {
        g[i] = -cols[i].iter().zip(r).map(|(x, y)| x * y).sum::<f64>();
        for j in 0..=i {
            let v: f64 = cols[i].iter().zip(&cols[j]).map(|(x, y)| x * y).sum();
            a[i * n + j] = v;
            a[j * n + i] = v;
        }
    }
    for i in 0..n {
        let d = a[i * n + i];
        a[i * n + i] = d + lambda * d.max(1e-12) + 1e-12;
    }
    solve_spd(&mut a, &mut g, n).then_some(g)
}

/// Solves `A x = b` in place for a symmetric positive definite `A` (row-major); `false` if not.
fn solve_spd(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_linear_problem_is_solved_in_one_undamped_step() {
        // r = J x - y with J = [[1, 0], [0, 2], [1, 1]], x* = [1, -1].
        let cols = vec![vec![1.0, 0.0, 1.0], vec![0.0, 2.0, 1.0]];
        let y = [1.0, -2.0, 0.0];
        let r: Vec<f64> = y.iter().map(|v| -v).collect();
        let d = super::step(&cols, &r, 0.0).unwrap();
        assert!(
            (d[0] - 1.0).abs() < 1e-9 && (d[1] + 1.0).abs() < 1e-9,
            "{d:?}"
        );
    }
}
