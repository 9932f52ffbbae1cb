//! The mesh type both face meshes share ([`FaceMesh`]: a triangle mesh over the face's parameter
//! plane, each vertex with its mouth-slit side, [`SlitSide`]) and locating a point on it
//! ([`BaryPoint`]). `face.rs` builds the meshes, `smooth_binding.rs` and `landmarks.rs` read them;
//! this file imports none of them.

/// Which edge of the mouth slit a vertex belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlitSide {
    None,
    Upper,
    Lower,
}

impl SlitSide {
    /// +1 on the upper lip, −1 on the lower, 0 off the slit.
    pub(crate) fn sign(self) -> f64 {
        match self {
            SlitSide::None => 0.0,
            SlitSide::Upper => 1.0,
            SlitSide::Lower => -1.0,
        }
    }
}

/// A triangle mesh over the face's parameter plane, lifted to 3D (head frame, metres).
#[derive(Clone, Debug)]
pub struct FaceMesh {
    /// Parameter coordinates `(u, v)` = `(y, z)` of each vertex.
    pub uv: Vec<[f64; 2]>,
    /// Rest positions in the head frame.
    pub pos: Vec<[f64; 3]>,
    /// Slit edge of each vertex.
    pub slit: Vec<SlitSide>,
    /// True where the vertex lies on the outer border (keyed to the skull).
    pub border: Vec<bool>,
    /// Triangles, counter-clockwise seen from the front (+x).
    pub tris: Vec<[usize; 3]>,
}

/// A point on a mesh: triangle index and barycentric weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaryPoint {
    pub tri: usize,
    pub weights: [f64; 3],
}

fn barycentric(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> [f64; 3] {
    let v0 = [b[0] - a[0], b[1] - a[1]];
    let v1 = [c[0] - a[0], c[1] - a[1]];
    let v2 = [p[0] - a[0], p[1] - a[1]];
    let den = v0[0] * v1[1] - v1[0] * v0[1];
    if den.abs() < 1e-18 {
        return [-1.0, -1.0, -1.0];
    }
    let w1 = (v2[0] * v1[1] - v1[0] * v2[1]) / den;
    let w2 = (v0[0] * v2[1] - v2[0] * v0[1]) / den;
    [1.0 - w1 - w2, w1, w2]
}

impl FaceMesh {
    /// Locates a parameter point on the mesh: the triangle that contains it, or the nearest one
    /// (weights clamped to the triangle). `slit` chooses the lip for points on the mouth slit.
    pub fn locate(&self, uv: [f64; 2], slit: SlitSide) -> BaryPoint {
        let p = [uv[0], uv[1] + 1e-7 * slit.sign()];
        let mut best = BaryPoint {
            tri: 0,
            weights: [1.0, 0.0, 0.0],
        };
        let mut best_score = f64::NEG_INFINITY;
        for (ti, t) in self.tris.iter().enumerate() {
            // Triangles on the other lip never take a point from this lip.
            if slit != SlitSide::None
                && t.iter()
                    .any(|&i| self.slit[i] != SlitSide::None && self.slit[i] != slit)
            {
                continue;
            }
            let w = barycentric(p, self.uv[t[0]], self.uv[t[1]], self.uv[t[2]]);
            let score = w[0].min(w[1]).min(w[2]);
            if score > best_score {
                best_score = score;
                best = BaryPoint {
                    tri: ti,
                    weights: w,
                };
            }
        }
        let mut w = best.weights.map(|x| x.max(0.0));
        let sum: f64 = w.iter().sum();
        if sum > 0.0 {
            w = w.map(|x| x / sum);
        }
        BaryPoint {
            tri: best.tri,
            weights: w,
        }
    }

    /// A point's position given vertex positions.
    pub fn eval(&self, p: &BaryPoint, pos: &[[f64; 3]]) -> [f64; 3] {
        let t = self.tris[p.tri];
        let mut out = [0.0; 3];
        for (k, &vi) in t.iter().enumerate() {
            for d in 0..3 {
                out[d] += p.weights[k] * pos[vi][d];
            }
        }
        out
    }
}
