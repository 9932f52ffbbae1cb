//! Prints how strongly each action unit and shape component moves the 70 landmarks (RMS, mm per
//! unit): what the landmark fit can and cannot identify.
use facetwin_models::embedded;

fn main() {
    let m = embedded();
    let zero = m.landmarks_3d(&m.zero_params()).unwrap().0;
    let rms = |l: &[[f64; 3]]| {
        (l.iter()
            .zip(&zero)
            .map(|(a, b)| (0..3).map(|d| (a[d] - b[d]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / 70.0)
            .sqrt()
            * 1e3
    };
    for (k, name) in m.expr_names.iter().enumerate() {
        let mut p = m.zero_params();
        p.expression[k] = 1.0;
        println!("{name:>6}: {:.3} mm", rms(&m.landmarks_3d(&p).unwrap().0));
    }
    for (k, name) in m.shape_names.iter().enumerate() {
        let mut p = m.zero_params();
        p.shape[k] = 1.0;
        println!("{name:>12}: {:.3} mm", rms(&m.landmarks_3d(&p).unwrap().0));
    }
}
