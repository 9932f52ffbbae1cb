//! The expression targets of a collection whose landmarks a detector labelled, as a real robot's
//! are: its neutral read through the same detector, and, where the dataset has no 3D landmarks
//! (a collection over the bus stores zeros), its 2D points alone.
//!
//! The one place where code that trains calls an instrument: the 68-point detector reads the
//! robot's neutral frame as it read the collection's frames (README, "Your robot", step 3). The
//! FER judge and `facetwin-judging` are never called here; what judges a face stays outside.

use std::path::Path;

use crate::error::Result;
use crate::fit::{
    self, FitTargets, LAMBDA_EXPRESSION, LAMBDA_SHAPE, NeutralFit, image_size, settle_neutral,
    targets,
};
use facetwin_models::embedded;
use facetwin_recordings::Dataset;

/// The targets `train etm-inv --target fit` uses: [`fit::fit_targets`] on a dataset with 3D
/// landmarks (the twin's, a simulated variant's); on one without (a real robot's),
/// [`fit_targets_as_collected`] on its 2D points, relative to the twin's neutral render read by the
/// same detector, and it says so. Fitting zeros as 3D targets, or the detected points against
/// the twin's exact neutral, would make every label wrong.
pub fn fit_targets_for(dir: &Path, twin: &mut facetwin_sim::FaceSim) -> Result<FitTargets> {
    if fit::has_3d_landmarks(&Dataset::open(dir)?)? {
        return fit::fit_targets(dir, twin);
    }
    eprintln!(
        "{}: no 3D landmarks (a real robot's collection): fitting the 2D points alone, relative to the twin's neutral face as the detector reads it",
        dir.display()
    );
    let det = crate::detect::open_for_dataset(dir)?;
    fit_targets_as_collected(dir, twin, &det, false)
}

/// [`fit::fit_targets`] for a dataset labelled by a landmark detector, as a real collection is: the
/// robot's neutral face is calibrated on its neutral frame through the same detector (`twin` is
/// the robot: settled at neutral, rendered at the dataset's size, detected), so the detector's own
/// gap at neutral is not read as expression in every sample, as it is when the neutral is
/// calibrated on the exact projections. With `use_3d` the neutral and every sample are fitted
/// with the exact 3D landmarks too (the twin's at neutral, the dataset's per sample), which only
/// a simulated robot has; without, with the 2D points only, as a real collection must.
pub fn fit_targets_as_collected(
    dir: &Path,
    twin: &mut facetwin_sim::FaceSim,
    detector: &facetwin_instruments::Detector,
    use_3d: bool,
) -> Result<FitTargets> {
    let ds = Dataset::open(dir)?;
    let model = embedded();
    let size = image_size(&ds)?;
    settle_neutral(twin)?;
    let frame = twin.render_rgb(size, size)?;
    let Some(points) = facetwin_collect::identify::detector_space::detect(
        detector,
        frame.width,
        frame.height,
        &frame.data,
    )?
    else {
        crate::error::bail!("the detector found no face in the robot's neutral frame ({size} px)");
    };
    let lm = twin.landmarks(size, size);
    let (mut px, mut visible) = (lm.pixels.clone(), lm.visible.clone());
    facetwin_collect::pts_landmarks::place_points(&mut px, &mut visible, &points, size, size);
    let world = use_3d.then_some(lm.world_m.as_slice());
    let nf = NeutralFit::from_landmarks(
        &model,
        &px,
        &visible,
        world,
        LAMBDA_SHAPE,
        LAMBDA_EXPRESSION,
    )?;
    targets(&ds, &nf)
}
