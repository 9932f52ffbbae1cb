//! `facetwin eval etm`: Table III of the paper on the test split of a twin dataset.
//!
//! Split in three: [`baselines`] makes each method's commands, [`closed_loop`] runs them on the
//! twin, [`report`] scores and writes. Nothing here trains on, or selects by, a test sample:
//! the RI-10 baseline trains on the train split and stops on the validation split like the ETM.

pub mod baselines;
pub mod closed_loop;
pub mod report;

use std::path::Path;

use crate::error::Result;
use facetwin_models::Split;

use crate::etm::{EtmArgs, read_targets};

/// Faces in `closed_loop.png`.
const PICTURE_FACES: usize = 4;

pub fn eval(
    inv_dir: &Path,
    etm_dir: &Path,
    out: &Path,
    args: &EtmArgs,
    twin: &mut facetwin_sim::FaceSim,
    closed_loop: usize,
) -> Result<()> {
    let t = read_targets(inv_dir)?;
    let (methods, sweep) = baselines::methods(&t, inv_dir, etm_dir, args)?;
    let (te_e, te_a) = (t.rows(&t.e, Split::Test), t.rows(&t.a, Split::Test));
    let head = facetwin_models::embedded();
    let (reader, size) = closed_loop::reader(&t, inv_dir, twin, &head)?;
    let commands: Vec<&[Vec<f32>]> = methods.iter().map(|m| m.commands.as_slice()).collect();
    let (closed, faces) = closed_loop::run(
        twin,
        &reader,
        size,
        &commands,
        &te_e,
        closed_loop,
        PICTURE_FACES,
    )?;
    let rows = report::rows(&methods, &te_a, &closed);
    let verdict = report::verdict(&methods, &closed);
    let sweep: Vec<(f64, f64)> = sweep
        .iter()
        .map(|s| (s.lambda_rec, s.validation_command_mse))
        .collect();
    // The picture: the dataset's image of each of the first test samples beside the twin's face
    // under the ETM's command for it.
    let want: Vec<u64> = t
        .test
        .iter()
        .take(faces.len())
        .map(|&p| t.index[p])
        .collect();
    let ds = facetwin_recordings::Dataset::open(Path::new(&t.dataset))?;
    let mut targets = std::collections::BTreeMap::new();
    for s in ds.samples(facetwin_recordings::StatusFilter::Only(
        facetwin_recordings::SampleStatus::Ok,
    )) {
        let s = s?;
        if want.contains(&s.index) {
            targets.insert(s.index, crate::image::decode(&s.image)?);
        }
    }
    let pairs: Vec<_> = want
        .iter()
        .zip(faces)
        .filter_map(|(i, ours)| targets.remove(i).map(|t| (t, ours)))
        .collect();
    // The dataset by its folder name: the report reads the same on every machine.
    let name = Path::new(&t.dataset)
        .file_name()
        .map_or_else(|| t.dataset.clone(), |n| n.to_string_lossy().into_owned());
    let cx = report::Header {
        dataset: &name,
        target: &t.target,
        train: facetwin_models::split::positions(&t.index, Split::Train).len(),
        validation: t.validation.len(),
        test: t.test.len(),
        closed_loop: closed.first().map_or(0, Vec::len),
        sweep: &sweep,
    };
    let md = report::markdown(&cx, &rows, &verdict, !pairs.is_empty());
    report::write(out, &md, &rows, pairs)?;
    print!("{md}");
    Ok(())
}
