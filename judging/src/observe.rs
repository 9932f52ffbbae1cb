//! One look at the twin: command, settle, render, detect. Shared by both evaluations.

use facetwin_instruments::{DetectedFace, Detector, RgbView};
use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_sim::{CameraModel, FaceSim, RgbImage, SettleOptions};

use crate::error::{JudgingError, Result};

/// What the camera and the detector saw of one settled command.
pub struct Look {
    pub image: RgbImage,
    /// The largest face the detector found, if any.
    pub face: Option<DetectedFace>,
    /// Render-skin vertices (world frame, m).
    pub skin_m: Vec<[f64; 3]>,
    pub camera: CameraModel,
}

/// Settles `command` from the twin's neutral rest and looks at it: the same history for every
/// command, so a reading does not depend on what was looked at before.
pub fn look(
    sim: &mut FaceSim,
    detector: &Detector,
    command: &[f64; ACTUATOR_COUNT],
    size_px: u32,
    what: &str,
) -> Result<Look> {
    look_with_box_shifts(sim, detector, command, size_px, what, 0)
}

/// [`look`], the face's points the mean over the detector's box shifted by `box_shift_px`
/// ([`Detector::detect_with_box_shifts`]).
pub fn look_with_box_shifts(
    sim: &mut FaceSim,
    detector: &Detector,
    command: &[f64; ACTUATOR_COUNT],
    size_px: u32,
    what: &str,
    box_shift_px: u32,
) -> Result<Look> {
    sim.reset();
    sim.set_command(command)?;
    let opts = SettleOptions::default();
    let r = sim.settle(&opts)?;
    if !r.settled {
        return Err(JudgingError::NotSettled {
            what: what.to_string(),
            steps: r.steps,
        });
    }
    let image = sim.render_rgb(size_px, size_px)?;
    let rgb = RgbView::new(image.width, image.height, &image.data)?;
    let face = detector
        .detect_with_box_shifts(&rgb, box_shift_px)
        .into_iter()
        .next();
    Ok(Look {
        face,
        skin_m: sim.skin_vertices(),
        camera: sim.camera(size_px, size_px),
        image,
    })
}
