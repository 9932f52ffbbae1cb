//! Prints how strongly each action unit and shape component moves the 70 landmarks (RMS over the
//! landmarks, and the largest single landmark's displacement with its index; mm per unit): what the
//! landmark fit can and cannot identify, and what to compare with measured maximal facial movements.
use facetwin_models::embedded;

fn main() {
    let m = embedded();
    let zero = m.landmarks_3d(&m.zero_params()).unwrap().0;
    let rms = |l: &[[f64; 3]]| {
        let d2: Vec<f64> = l
            .iter()
            .zip(&zero)
            .map(|(a, b)| (0..3).map(|d| (a[d] - b[d]).powi(2)).sum::<f64>())
            .collect();
        let (i_max, max) =
            d2.iter().enumerate().fold(
                (0, 0.0_f64),
                |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc },
            );
        format!(
            "{:.3} mm RMS, max {:.2} mm at landmark {i_max}",
            (d2.iter().sum::<f64>() / d2.len() as f64).sqrt() * 1e3,
            max.sqrt() * 1e3
        )
    };
    for (k, name) in m.expr_names.iter().enumerate() {
        let mut p = m.zero_params();
        p.expression[k] = 1.0;
        println!("{name:>6}: {}", rms(&m.landmarks_3d(&p).unwrap().0));
    }
    let open = facetwin_models::embedded::lid_opening_m(&zero);
    let mut p = m.zero_params();
    if let Some(k) = facetwin_models::au_index("AU43") {
        p.expression[k] = 1.0;
    }
    let closed = facetwin_models::embedded::lid_opening_m(&m.landmarks_3d(&p).unwrap().0);
    println!(
        "lids: {:.2} mm apart at neutral, {:.2} mm at a full AU43",
        open * 1e3,
        closed * 1e3
    );
    for (k, name) in m.shape_names.iter().enumerate() {
        let mut p = m.zero_params();
        p.shape[k] = 1.0;
        println!("{name:>12}: {}", rms(&m.landmarks_3d(&p).unwrap().0));
    }
}
