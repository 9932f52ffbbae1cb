//! The damped normal-equation step `(JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr` (Marquardt's scaling makes
//! the damping unit-free, so metres, radians and log-scales share one `λ`), solved by Cholesky.
//! The normal equations are formed once per linearisation; each trial damps a copy.
//!
//! Two kernels, because their sums run in different orders and so differ in the last bits:
//! - [`Columns`]: a Jacobian given column by column (identify's finite differences, one column
//!   per parameter), products as plain sequential sums, a small Cholesky of its own;
//! - [`Dense`]: an nalgebra Jacobian (the landmark fit's), products and Cholesky by nalgebra,
//!   with parameters that can be held for one linearisation (a bound the gradient pushes
//!   against, projected Levenberg-Marquardt).
//!
//! Each keeps its caller's numbers exactly, diagonal floor included.

use nalgebra::{DMatrix, DVector};

/// Normal equations of a Jacobian given by columns, `n × n` row-major.
#[derive(Clone, Debug)]
pub struct Columns {
    a: Vec<f64>,
    g: Vec<f64>,
    n: usize,
}

impl Columns {
    /// The floor under a diagonal entry that the damping scales, and the jitter added to every
    /// diagonal entry (a parameter the residuals do not see still gets a solvable system).
    pub const DIAGONAL_FLOOR: f64 = 1e-12;
    pub const JITTER: f64 = 1e-12;

    /// `JᵀJ` and `−Jᵀr` of the columns `cols` (each as long as `r`).
    pub fn new(cols: &[Vec<f64>], r: &[f64]) -> Self {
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
        Self { a, g, n }
    }

    /// The step `δ` at damping `lambda`, one entry per column, or `None` when the damped
    /// matrix is not positive definite.
    pub fn step(&self, lambda: f64) -> Option<Vec<f64>> {
        let n = self.n;
        let mut a = self.a.clone();
        let mut g = self.g.clone();
        for i in 0..n {
            let d = a[i * n + i];
            a[i * n + i] = d + lambda * d.max(Self::DIAGONAL_FLOOR) + Self::JITTER;
        }
        solve_spd(&mut a, &mut g, n).then_some(g)
    }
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

/// Normal equations of a dense Jacobian, formed by nalgebra, with parameters that may be held.
#[derive(Clone, Debug)]
pub struct Dense {
    jtj: DMatrix<f64>,
    g: DVector<f64>,
    held: Vec<bool>,
}

impl Dense {
    /// The floor under a diagonal entry that the damping scales.
    pub const DIAGONAL_FLOOR: f64 = 1e-9;

    /// `JᵀJ` and `Jᵀr` of the Jacobian `j` and residuals `r`.
    pub fn new(j: &DMatrix<f64>, r: &DVector<f64>) -> Self {
        let jt = j.transpose();
        let jtj = &jt * j;
        let g = &jt * r;
        Self {
            jtj,
            g,
            held: Vec::new(),
        }
    }

    /// `Jᵀr`, half the cost's gradient (e.g. to decide which bounded parameters to hold).
    pub fn gradient(&self) -> &DVector<f64> {
        &self.g
    }

    /// Holds the parameters `held` marks: their step is zero (a parameter past the end of
    /// `held` is free).
    pub fn hold(&mut self, held: Vec<bool>) {
        self.held = held;
    }

    /// The step `δ` at damping `lambda`, or `None` when the damped matrix is not positive
    /// definite.
    pub fn step(&self, lambda: f64) -> Option<Vec<f64>> {
        let np = self.g.len();
        let mut a = self.jtj.clone();
        let mut rhs = -&self.g;
        for d in 0..np {
            if self.held.get(d).copied().unwrap_or(false) {
                for k in 0..np {
                    a[(d, k)] = 0.0;
                    a[(k, d)] = 0.0;
                }
                a[(d, d)] = 1.0;
                rhs[d] = 0.0;
            } else {
                a[(d, d)] += lambda * (self.jtj[(d, d)].max(Self::DIAGONAL_FLOOR));
            }
        }
        a.cholesky()
            .map(|ch| ch.solve(&rhs).iter().copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // r = J x − y with J = [[1, 0], [0, 2], [1, 1]], x* = [1, −1]: from x = 0 one undamped
    // step lands on x*.
    const Y: [f64; 3] = [1.0, -2.0, 0.0];

    fn close(d: &[f64], want: [f64; 2]) -> bool {
        (d[0] - want[0]).abs() < 1e-9 && (d[1] - want[1]).abs() < 1e-9
    }

    #[test]
    fn a_linear_problem_is_solved_in_one_undamped_step_by_columns() {
        let cols = vec![vec![1.0, 0.0, 1.0], vec![0.0, 2.0, 1.0]];
        let r: Vec<f64> = Y.iter().map(|v| -v).collect();
        let d = Columns::new(&cols, &r).step(0.0).unwrap();
        assert!(close(&d, [1.0, -1.0]), "{d:?}");
    }

    #[test]
    fn a_linear_problem_is_solved_in_one_undamped_step_dense_and_a_held_parameter_stays() {
        let j = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 2.0, 1.0, 1.0]);
        let r = DVector::from_iterator(3, Y.iter().map(|v| -v));
        let mut n = Dense::new(&j, &r);
        let d = n.step(0.0).unwrap();
        assert!(close(&d, [1.0, -1.0]), "{d:?}");
        // Holding x₀: column 1 alone, 5 δ₁ = −4.
        n.hold(vec![true, false]);
        let d = n.step(0.0).unwrap();
        assert_eq!(d[0], 0.0);
        assert!((d[1] - (-4.0 / 5.0)).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn damping_shortens_the_step() {
        let cols = vec![vec![1.0, 0.0, 1.0], vec![0.0, 2.0, 1.0]];
        let r: Vec<f64> = Y.iter().map(|v| -v).collect();
        let c = Columns::new(&cols, &r);
        let norm = |d: Vec<f64>| d.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm(c.step(10.0).unwrap()) < norm(c.step(0.0).unwrap()));
    }

    #[test]
    fn an_indefinite_system_has_no_step() {
        // A damping cannot rescue a NaN.
        let cols = vec![vec![f64::NAN, 0.0]];
        assert!(Columns::new(&cols, &[1.0, 1.0]).step(1.0).is_none());
    }
}
