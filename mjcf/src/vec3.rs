//! The project's one set of `[f64; 3]` helpers: the rig and the MJCF writer here, the visibility
//! test in `facetwin-sim`, identify's parameter space in `facetwin-collect` (and tests elsewhere)
//! use these instead of copies of their own.
//!
//! Plain arrays, because that is what descriptions, landmarks and MuJoCo's positions are; a
//! crate that does linear algebra proper (rotations, matrices) uses nalgebra. Each function's
//! arithmetic is written out in a fixed order (`a·b = a₀b₀ + a₁b₁ + a₂b₂`, left to right, the
//! same order as nalgebra's 3-vector `dot` and `cross`), so moving a caller onto it changes none
//! of its numbers.

/// `a + b`.
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a - b`.
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a · b`.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a × b`.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `|a|`.
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Euclidean distance.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

/// `a / |a|` (NaN for a zero vector; see [`unit`] and [`normalise_floored`]).
pub fn normalise(a: [f64; 3]) -> [f64; 3] {
    let n = norm(a);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// `a / max(|a|, min_norm)`: a direction that stays finite for a (near-)zero vector (a zero
/// vector stays zero).
pub fn normalise_floored(a: [f64; 3], min_norm: f64) -> [f64; 3] {
    let n = norm(a).max(min_norm);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// `a / |a|`, or `None` when `|a|` is zero or not finite.
pub fn unit(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm(a);
    (n > 0.0 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// Area of the triangle `abc`.
pub fn triangle_area(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let cr = cross(sub(b, a), sub(c, a));
    0.5 * norm(cr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_helpers_agree_with_hand_computed_values() {
        let (a, b) = ([1.0, 2.0, 2.0], [0.0, 1.0, 0.0]);
        assert_eq!(add(a, b), [1.0, 3.0, 2.0]);
        assert_eq!(sub(a, b), [1.0, 1.0, 2.0]);
        assert_eq!(dot(a, b), 2.0);
        assert_eq!(cross([1.0, 0.0, 0.0], b), [0.0, 0.0, 1.0]);
        assert_eq!(norm(a), 3.0);
        assert_eq!(dist(a, [1.0, 2.0, -1.0]), 3.0);
        assert_eq!(normalise(a), [1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0]);
        assert_eq!(unit(a), Some(normalise(a)));
        assert_eq!(unit([0.0; 3]), None);
        assert_eq!(normalise_floored([0.0; 3], 1e-12), [0.0; 3]);
        assert_eq!(normalise_floored(a, 1e-12), normalise(a));
        assert_eq!(
            triangle_area([0.0; 3], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]),
            3.0
        );
    }
}
