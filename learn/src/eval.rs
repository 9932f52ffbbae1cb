//! `facetwin eval representations FACES_DIR`: the paper's Tables I and II on a synthetic face set
//! (`facetwin faces generate --prototypes M`), for the representations available so far:
//! landmark-based (the 68 2D landmarks, centred and divided by the inter-ocular distance, as
//! landmark-driven imitation methods use them) and the landmark fit of the head model (`e` from
//! [`facetwin_models::fit`]); the random-generation (RG) baseline for Table II. The EDM joins as a
//! third representation when it exists.
//!
//! Writes `report.md`, `report.json` and `tsne.png` (left: landmark-based, right: fit; colours
//! in the report).

use std::path::Path;

use crate::error::{Context, Result};
use facetwin_models::metrics::{class_cv, mse_mae, paper_cv, tsne};
use facetwin_models::{FitOptions, Fitter, embedded};
use rand::Rng;

use crate::faces::PROTOTYPES;
use facetwin_collect::generate::sampler::{normal, sample_rng};

pub(crate) fn landmark_representation(px: &[f64]) -> Vec<f64> {
    let p: Vec<[f64; 2]> = px.chunks_exact(2).take(68).map(|c| [c[0], c[1]]).collect();
    let c = p
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / 68.0, a[1] + q[1] / 68.0]);
    let eye = |r: std::ops::Range<usize>| {
        let k = r.len() as f64;
        r.fold([0.0, 0.0], |a, i| [a[0] + p[i][0] / k, a[1] + p[i][1] / k])
    };
    let (l, r) = (eye(36..42), eye(42..48));
    let iod = ((l[0] - r[0]).powi(2) + (l[1] - r[1]).powi(2))
        .sqrt()
        .max(1e-9);
    p.iter()
        .flat_map(|q| [(q[0] - c[0]) / iod, (q[1] - c[1]) / iod])
        .collect()
}

pub fn representations(dir: &Path, out: &Path, edm: Option<&Path>) -> Result<()> {
    let set = crate::prototype_set::PrototypeSet::open(dir)?;
    let (lshape, lm) = set.tensor("landmarks_px")?;
    let (_, vis) = set.tensor("landmarks_visible")?;
    let (eshape, e_true) = set.tensor("expression")?;
    let (sshape, m_true) = set.tensor("shape")?;
    let n = lshape[0];
    let class = set.class.clone();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let model = embedded();
    let fitter = Fitter::new(&model);
    let opts = FitOptions {
        lambda_shape: 1.0,
        lambda_expression: 1.0,
        lambda_pose: 1e-2,
        ..FitOptions::default()
    };
    let (e_dim, s_dim) = (eshape[1], sshape[1]);
    let mut rep_lm = Vec::with_capacity(n);
    let mut rep_fit = Vec::with_capacity(n);
    let mut m_fit = Vec::with_capacity(n);
    let bar = indicatif::ProgressBar::new(n as u64);
    for i in 0..n {
        let px: Vec<[f64; 2]> = lm[i * 140..(i + 1) * 140]
            .chunks_exact(2)
            .map(|c| [c[0], c[1]])
            .collect();
        let v: Vec<bool> = vis[i * 70..(i + 1) * 70].iter().map(|&x| x > 0.5).collect();
        rep_lm.push(landmark_representation(&lm[i * 140..(i + 1) * 140]));
        let r = fitter
            .fit(&px, &v, None, &opts)
            .with_context(|| format!("fitting face {i}"))?;
        rep_fit.push(r.params.expression.clone());
        m_fit.push(r.params.shape.clone());
        bar.inc(1);
    }
    bar.finish_and_clear();
    // The EDM, when given: e and m straight from the images.
    let edm_pred = match edm {
        Some(model_dir) => {
            let model = facetwin_models::edm_ensemble::LoadedEdm::load(model_dir)?;
            let (data, _) = crate::edm::load_faces(dir, model.saved().edm.image_size)?;
            let p = model.infer(&embedded(), &data.images, data.n)?;
            Some((
                p.iter().map(|x| x.expression.clone()).collect::<Vec<_>>(),
                p.iter().map(|x| x.shape.clone()).collect::<Vec<_>>(),
            ))
        }
        None => None,
    };
    let e_truth: Vec<Vec<f64>> = e_true.chunks_exact(e_dim).map(<[f64]>::to_vec).collect();
    let m_truth: Vec<Vec<f64>> = m_true.chunks_exact(s_dim).map(<[f64]>::to_vec).collect();
    // RG: random representations from the generator's priors.
    let mut rng = sample_rng(0, 99, 0);
    let e_rg: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..e_dim)
                .map(|_| {
                    if rng.random_bool(0.3) {
                        rng.random_range(0.0..1.0)
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    // Morphologies as `faces generate` draws them: N(0, σ_j²) with the model's population SDs.
    let m_rg: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..s_dim)
                .map(|j| {
                    model.shape_sd.get(j).copied().unwrap_or(1.0)
                        * normal(&mut rng).clamp(-2.5, 2.5)
                })
                .collect()
        })
        .collect();
    let cv_lm = class_cv(&rep_lm, &class, PROTOTYPES.len());
    let cv_fit = class_cv(&rep_fit, &class, PROTOTYPES.len());
    let pcv_lm = paper_cv(&rep_lm, &class, PROTOTYPES.len());
    let pcv_fit = paper_cv(&rep_fit, &class, PROTOTYPES.len());
    // The trivial predictors of Table II: all zeros (no AU, the mean morphology) and the
    // generator's prior mean (each AU active with p = 0.3 at U(0, 1): 0.15; morphology 0).
    let e_zero = vec![vec![0.0; e_dim]; n];
    let e_mean = vec![vec![0.15; e_dim]; n];
    let m_zero = vec![vec![0.0; s_dim]; n];
    let (e_mse_fit, e_mae_fit) = mse_mae(&rep_fit, &e_truth);
    let (m_mse_fit, m_mae_fit) = mse_mae(&m_fit, &m_truth);
    let (e_mse_rg, e_mae_rg) = mse_mae(&e_rg, &e_truth);
    let (m_mse_rg, m_mae_rg) = mse_mae(&m_rg, &m_truth);
    let all = |a: &[Vec<f64>], b: &[Vec<f64>]| -> Vec<Vec<f64>> {
        a.iter()
            .zip(b)
            .map(|(x, y)| x.iter().chain(y).copied().collect())
            .collect()
    };
    let (all_mse_fit, all_mae_fit) = mse_mae(&all(&rep_fit, &m_fit), &all(&e_truth, &m_truth));
    let (all_mse_rg, all_mae_rg) = mse_mae(&all(&e_rg, &m_rg), &all(&e_truth, &m_truth));

    let table_ii = |e: &[Vec<f64>], m: &[Vec<f64>]| {
        let (em, ea) = mse_mae(e, &e_truth);
        let (mm, ma) = mse_mae(m, &m_truth);
        let (am, aa) = mse_mae(&all(e, m), &all(&e_truth, &m_truth));
        [em, ea, mm, ma, am, aa]
    };
    let zero_row = table_ii(&e_zero, &m_zero);
    let mean_row = table_ii(&e_mean, &m_zero);
    let edm_rows = edm_pred.as_ref().map(|(e, m)| {
        (
            class_cv(e, &class, PROTOTYPES.len()),
            table_ii(e, m),
            paper_cv(e, &class, PROTOTYPES.len()),
        )
    });
    let names: Vec<&str> = PROTOTYPES.iter().map(|p| p.0).collect();
    let mut md = String::new();
    md.push_str(&format!(
        "# Representations on {} ({n} faces, {} morphologies)\n\n",
        dir.file_name().map_or_else(
            || dir.display().to_string(),
            |d| d.to_string_lossy().into_owned()
        ),
        n / PROTOTYPES.len()
    ));
    md.push_str("## Table I: CV per expression class across morphologies (lower is better)\n\n");
    md.push_str("CV_c = 100 · RMS within-class standard deviation / RMS spread of the class means around their mean (see `models/src/metrics.rs`).\n\n");
    md.push_str(&format!(
        "| representation | {} |\n|---|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    ));
    let row = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(" | ")
    };
    md.push_str(&format!(
        "| landmark-based (68 × 2D, inter-ocular normalised) | {} |\n",
        row(&cv_lm)
    ));
    md.push_str(&format!(
        "| head-model landmark fit (e, {e_dim} AUs) | {} |\n",
        row(&cv_fit)
    ));
    if let Some((cv, _, _)) = &edm_rows {
        md.push_str(&format!(
            "| EDM (e, {e_dim} AUs, from the image) | {} |\n",
            row(cv)
        ));
    }
    md.push_str("\nThe paper's CV, 100 · σ / μ per class (RMS within-class standard deviation over the RMS magnitude of the class mean; `paper_cv` in `models/src/metrics.rs`). It needs a representation whose zero means nothing: landmark coordinates about the centroid in inter-ocular units (the mean is the average face) and AU intensities (zero = absent). The neutral class's mean AU vector is near zero, so its CV in AUs is large or undefined (NaN); the measure above does not have that problem, which is why both are given.\n\n");
    md.push_str(&format!(
        "| representation | {} |\n|---|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    ));
    md.push_str(&format!(
        "| landmark-based (68 × 2D, inter-ocular normalised) | {} |\n",
        row(&pcv_lm)
    ));
    md.push_str(&format!(
        "| head-model landmark fit (e, {e_dim} AUs) | {} |\n",
        row(&pcv_fit)
    ));
    if let Some((_, _, pcv)) = &edm_rows {
        md.push_str(&format!(
            "| EDM (e, {e_dim} AUs, from the image) | {} |\n",
            row(pcv)
        ));
    }
    md.push('\n');
    md.push_str("## Table II: error against the true parameters\n\n| method | e MSE | e MAE | m MSE | m MAE | all MSE | all MAE |\n|---|---|---|---|---|---|---|\n");
    md.push_str(&format!("| landmark fit | {e_mse_fit:.4} | {e_mae_fit:.4} | {m_mse_fit:.4} | {m_mae_fit:.4} | {all_mse_fit:.4} | {all_mae_fit:.4} |\n"));
    if let Some((_, t, _)) = &edm_rows {
        md.push_str(&format!(
            "| EDM | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            t[0], t[1], t[2], t[3], t[4], t[5]
        ));
    }
    md.push_str(&format!("| RG (random generation) | {e_mse_rg:.4} | {e_mae_rg:.4} | {m_mse_rg:.4} | {m_mae_rg:.4} | {all_mse_rg:.4} | {all_mae_rg:.4} |\n"));
    for (name, t) in [
        ("zeros (no AU, mean morphology)", &zero_row),
        ("prior mean (AUs 0.15, mean morphology)", &mean_row),
    ] {
        md.push_str(&format!(
            "| {name} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            t[0], t[1], t[2], t[3], t[4], t[5]
        ));
    }
    if let Some((_, t, _)) = &edm_rows {
        let verdict = |ours: f64, zero: f64| {
            if ours <= 0.5 * zero {
                "at most half of"
            } else if ours < zero {
                "below, but more than half of,"
            } else {
                "not below"
            }
        };
        md.push_str(&format!(
            "\nThe EDM's e MSE {:.4} is {} the zero predictor's {:.4}; its e MAE {:.4} is {} the zero predictor's {:.4}.\n",
            t[0],
            verdict(t[0], zero_row[0]),
            zero_row[0],
            t[1],
            verdict(t[1], zero_row[1]),
            zero_row[1]
        ));
    }
    md.push('\n');
    md.push_str(&format!(
        "`tsne.png`: t-SNE (Barnes-Hut, perplexity 30, 500 iterations) of the landmark-based representation, the fit{}; one colour per expression (legend in the picture).\n",
        if edm_rows.is_some() { " and the EDM" } else { "" }
    ));
    let md_path = out.join("report.md");
    std::fs::write(&md_path, &md).with_context(|| format!("cannot write {}", md_path.display()))?;
    let json = serde_json::json!({
        "faces": dir.file_name().map(|d| d.to_string_lossy().into_owned()),
        "n": n,
        "classes": names,
        "cv_definition": "100 * RMS within-class std / RMS spread of class means",
        "table_i": {"landmark_based": cv_lm, "landmark_fit": cv_fit, "edm": edm_rows.as_ref().map(|r| r.0.clone())},
        "paper_cv_definition": "100 * RMS within-class std / RMS magnitude of the class mean",
        "table_i_paper_cv": {"landmark_based": pcv_lm, "landmark_fit": pcv_fit, "edm": edm_rows.as_ref().map(|r| r.2.clone())},
        "edm_table_ii": edm_rows.as_ref().map(|r| serde_json::json!({"e_mse": r.1[0], "e_mae": r.1[1], "m_mse": r.1[2], "m_mae": r.1[3], "all_mse": r.1[4], "all_mae": r.1[5]})),
        "table_ii": {
            "landmark_fit": {"e_mse": e_mse_fit, "e_mae": e_mae_fit, "m_mse": m_mse_fit, "m_mae": m_mae_fit, "all_mse": all_mse_fit, "all_mae": all_mae_fit},
            "rg": {"e_mse": e_mse_rg, "e_mae": e_mae_rg, "m_mse": m_mse_rg, "m_mae": m_mae_rg, "all_mse": all_mse_rg, "all_mae": all_mae_rg},
            "zeros": {"e_mse": zero_row[0], "e_mae": zero_row[1], "m_mse": zero_row[2], "m_mae": zero_row[3], "all_mse": zero_row[4], "all_mae": zero_row[5]},
            "prior_mean": {"e_mse": mean_row[0], "e_mae": mean_row[1], "m_mse": mean_row[2], "m_mae": mean_row[3], "all_mse": mean_row[4], "all_mae": mean_row[5]},
        },
    });
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&json)?,
    )
    .context("cannot write report.json")?;
    let mut embedded: Vec<(&str, Vec<[f64; 2]>)> = vec![
        ("landmark-based", tsne(&rep_lm, 30.0, 500, 7)),
        ("head-model landmark fit (e)", tsne(&rep_fit, 30.0, 500, 7)),
    ];
    if let Some((e, _)) = &edm_pred {
        embedded.push(("EDM (e from the image)", tsne(e, 30.0, 500, 7)));
    }
    let panels: Vec<crate::plot::ScatterPanel> = embedded
        .iter()
        .map(|(title, points)| crate::plot::ScatterPanel {
            title: (*title).to_string(),
            x_label: "t-SNE 1".into(),
            y_label: "t-SNE 2".into(),
            points,
            class: &class,
        })
        .collect();
    let class_names: Vec<String> = names.iter().map(|n| (*n).to_string()).collect();
    let pic = crate::plot::scatter_panels(&panels, &class_names, 400)?;
    std::fs::write(out.join("tsne.png"), facetwin_sim::encode_png(&pic)?)
        .context("cannot write tsne.png")?;
    print!("{md}");
    println!("wrote {}, report.json, tsne.png", md_path.display());
    Ok(())
}
