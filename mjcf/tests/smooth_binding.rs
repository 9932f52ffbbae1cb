//! The smooth binding of the render skin ([`facetwin_mjcf::smooth_binding`]) on the default face's
//! meshes: weights that sum to one and reproduce linear fields, and physics vertices that move their
//! own render points exactly. Here rather than in `smooth_binding.rs`' unit tests, so that
//! `smooth_binding.rs` does not import `face.rs`, which builds the meshes and imports it.

use facetwin_mjcf::Description;
use facetwin_mjcf::face::build_meshes;
use facetwin_mjcf::smooth_binding::{same_lip, smooth_binding};

#[test]
fn weights_sum_to_one_and_reproduce_linear_fields() {
    let d = Description::default();
    let m = build_meshes(&d.face);
    let b = smooth_binding(&m.physics, &m.render);
    // A displacement linear in (u, v) is reproduced exactly wherever the linear binding
    // reproduces it (render vertices inside the physics mesh; a few at the border lie just
    // outside it and are clamped onto its edge by both bindings).
    let f = |uv: [f64; 2]| 0.3 + 2.0 * uv[0] - 5.0 * uv[1];
    let eval =
        |ws: &[(usize, f64)]| -> f64 { ws.iter().map(|&(pv, w)| w * f(m.physics.uv[pv])).sum() };
    let mut inside = 0;
    for (rv, ws) in b.iter().enumerate() {
        let s: f64 = ws.iter().map(|p| p.1).sum();
        assert!((s - 1.0).abs() < 1e-9, "render vertex {rv}: sum {s}");
        let want = f(m.render.uv[rv]);
        if (eval(&m.binding[rv]) - want).abs() < 1e-9 {
            inside += 1;
            assert!(
                (eval(ws) - want).abs() < 1e-9,
                "render vertex {rv}: {} vs {want}",
                eval(ws)
            );
        }
    }
    assert!(inside * 10 > b.len() * 8, "{inside} of {} inside", b.len());
}

#[test]
fn a_physics_vertex_moves_its_own_render_point_exactly_and_no_lip_takes_the_other() {
    let d = Description::default();
    let m = build_meshes(&d.face);
    let b = smooth_binding(&m.physics, &m.render);
    let mut hits = 0;
    for (rv, ws) in b.iter().enumerate() {
        for &(pv, _) in ws {
            assert!(
                same_lip(m.render.slit[rv], m.physics.slit[pv]),
                "{rv} <- {pv}"
            );
        }
        let uv = m.render.uv[rv];
        if let Some(pv) = (0..m.physics.uv.len()).find(|&i| {
            (m.physics.uv[i][0] - uv[0]).abs() < 1e-12
                && (m.physics.uv[i][1] - uv[1]).abs() < 1e-12
                && m.physics.slit[i] == m.render.slit[rv]
        }) {
            hits += 1;
            // Exact up to the 1e-7 m nudge `locate` gives points on the slit.
            for &(q, w) in ws {
                let want = if q == pv { 1.0 } else { 0.0 };
                assert!(
                    (w - want).abs() < 1e-4,
                    "render vertex {rv} on physics vertex {pv}: {ws:?}"
                );
            }
        }
    }
    assert!(
        hits > 100,
        "only {hits} render vertices sit on physics vertices"
    );
}
