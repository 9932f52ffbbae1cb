//! The FLAME `.npz` loader on a small synthetic file written in FLAME's layout and axes: the
//! embedded model exported as if it were FLAME must come back as the same model.

use facetwin_models::embedded;
use facetwin_models::flame::load_flame_npz;
use facetwin_models::head::{JOINT_GLOBAL, JOINT_JAW, JointSource, LandmarkEmbedding};
use facetwin_models::npy::write_npz;

/// FLAME axes from the twin's: (x, y, z)_flame = (y, z, x)_ours.
fn to_flame(p: [f64; 3]) -> [f64; 3] {
    [p[1], p[2], p[0]]
}

fn write_flame_like(path: &std::path::Path, drop: Option<&str>) {
    let m = embedded();
    let v0 = m.vertex_count();
    let JointSource::Fixed(joints) = &m.joints else {
        panic!("embedded joints are fixed")
    };
    // Five extra (unused) vertices at the joints, so a J_regressor can reproduce them exactly.
    let v = v0 + joints.len();
    let mut vt = Vec::new();
    for p in m.template_m.iter().chain(joints.iter()) {
        vt.extend(to_flame(*p));
    }
    let (s, e) = (m.shape_count(), m.expr_count());
    let k = s + e;
    let mut sd = vec![0.0; v * 3 * k];
    for i in 0..v0 {
        for j in 0..k {
            let col = if j < s {
                [
                    m.shape_dirs[(3 * i, j)],
                    m.shape_dirs[(3 * i + 1, j)],
                    m.shape_dirs[(3 * i + 2, j)],
                ]
            } else {
                [
                    m.expr_dirs[(3 * i, j - s)],
                    m.expr_dirs[(3 * i + 1, j - s)],
                    m.expr_dirs[(3 * i + 2, j - s)],
                ]
            };
            let f = to_flame(col);
            for d in 0..3 {
                sd[(i * 3 + d) * k + j] = f[d];
            }
        }
    }
    let mut jr = vec![0.0; 5 * v];
    for j in 0..5 {
        jr[j * v + v0 + j] = 1.0;
    }
    let mut w = vec![0.0; v * 5];
    for i in 0..v {
        for j in 0..5 {
            w[i * 5 + j] = if i < v0 {
                m.weights[(i, j)]
            } else if j == 1 {
                1.0
            } else {
                0.0
            };
        }
    }
    let kt = vec![4294967295.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 2.0, 3.0, 4.0];
    let f: Vec<f64> = m.faces.iter().flatten().map(|&x| f64::from(x)).collect();
    let (mut fi, mut bc) = (Vec::new(), Vec::new());
    for l in m.landmarks.iter().take(68) {
        let LandmarkEmbedding::Mesh { face, weights } = l else {
            panic!("68 mesh landmarks")
        };
        fi.push(*face as f64);
        bc.extend(weights);
    }
    let mut arrays = vec![
        ("v_template", vec![v, 3], vt),
        ("shapedirs", vec![v, 3, k], sd),
        ("posedirs", vec![v, 3, 36], vec![0.0; v * 3 * 36]),
        ("J_regressor", vec![5, v], jr),
        ("weights", vec![v, 5], w),
        ("kintree_table", vec![2, 5], kt),
        ("f", vec![m.faces.len(), 3], f),
        ("lmk_faces_idx", vec![68], fi),
        ("lmk_bary_coords", vec![68, 3], bc),
    ];
    if let Some(d) = drop {
        arrays.retain(|(n, _, _)| *n != d);
    }
    write_npz(path, &arrays).unwrap();
}

#[test]
fn flame_layout_file_loads_as_the_same_model() {
    let path = std::env::temp_dir().join(format!("facetwin-flame-{}.npz", std::process::id()));
    write_flame_like(&path, None);
    let m = embedded();
    let f = load_flame_npz(&path, Some(m.shape_count())).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(
        (f.shape_count(), f.expr_count()),
        (m.shape_count(), m.expr_count())
    );
    assert_eq!(f.parents, m.parents);
    let mut p = m.zero_params();
    p.shape[0] = 0.7;
    p.shape[4] = -1.2;
    p.expression[8] = 0.6;
    p.pose.joints_aa_rad[JOINT_JAW] = [0.0, 0.15, 0.0];
    p.pose.joints_aa_rad[JOINT_GLOBAL] = [0.05, -0.1, 0.2];
    let (a, _) = m.landmarks_3d(&p).unwrap();
    let (b, has) = f.landmarks_3d(&p).unwrap();
    for i in 0..68 {
        assert!(has[i]);
        let d = ((a[i][0] - b[i][0]).powi(2)
            + (a[i][1] - b[i][1]).powi(2)
            + (a[i][2] - b[i][2]).powi(2))
        .sqrt();
        assert!(d < 1e-9, "landmark {i} differs by {d} m");
    }
    assert!(!has[68] && !has[69], "a FLAME file has no pupil landmarks");
}

#[test]
fn missing_or_misshapen_arrays_are_named() {
    let path = std::env::temp_dir().join(format!("facetwin-flame-bad-{}.npz", std::process::id()));
    write_flame_like(&path, Some("J_regressor"));
    let e = load_flame_npz(&path, None).unwrap_err().to_string();
    assert!(
        e.contains("J_regressor") && e.contains(path.to_str().unwrap()),
        "{e}"
    );
    std::fs::write(&path, b"not a zip").unwrap();
    let e = load_flame_npz(&path, None).unwrap_err().to_string();
    assert!(e.contains("npz"), "{e}");
    let _ = std::fs::remove_file(&path);
}
