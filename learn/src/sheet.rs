//! The contact sheet of the twin's face: every expression preset (and, if asked, every left and
//! midline facial actuator alone at full command), each settled from the neutral face and
//! rendered by the robot camera, with its name as caption (`facetwin sheet`).

use facetwin_mjcf::ACTUATOR_COUNT;
use facetwin_mjcf::presets::{PRESET_NAMES, preset};
use facetwin_sim::{FaceSim, RgbImage};

use crate::error::{Context, Result};
use crate::plot::{CaptionedItem, captioned_sheet};

/// Settle budget of a pose a user asked to see (steps).
pub const POSE_MAX_STEPS: usize = 400;

/// The sheet's items: a caption and the command shown.
pub fn sheet_items(actuators: bool) -> Result<Vec<(String, [f64; ACTUATOR_COUNT])>> {
    let mut items: Vec<(String, [f64; ACTUATOR_COUNT])> = PRESET_NAMES
        .iter()
        .map(|n| Ok((n.to_string(), preset(n).context("preset")?)))
        .collect::<Result<_>>()?;
    if actuators {
        for spec in facetwin_mjcf::ACTUATORS
            .iter()
            .take(facetwin_mjcf::FACIAL_COUNT)
            .filter(|s| !s.name.ends_with("_r"))
        {
            let mut a = facetwin_mjcf::actuators::neutral_command();
            a[spec.index] = 1.0;
            items.push((format!("{} = 1", spec.name), a));
        }
    }
    Ok(items)
}

/// Renders `items` at `size_px` into one sheet, four to a row.
pub fn contact_sheet(
    sim: &mut FaceSim,
    items: &[(String, [f64; ACTUATOR_COUNT])],
    size_px: u32,
) -> Result<RgbImage> {
    let mut frames = Vec::with_capacity(items.len());
    for (name, a) in items {
        sim.reset();
        sim.settle_or_fail(POSE_MAX_STEPS)?;
        sim.set_command(a)?;
        sim.settle_or_fail(POSE_MAX_STEPS)?;
        frames.push(CaptionedItem {
            image: sim.render_rgb(size_px, size_px)?,
            dots: Vec::new(),
            caption: vec![name.clone()],
        });
    }
    captioned_sheet(&frames, 4)
}
