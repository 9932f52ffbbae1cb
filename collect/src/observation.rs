//! How a twin dataset's frames were observed: the image size and the renderer's anti-aliasing.
//!
//! The EDM's reading of an image depends on how it was rendered: at 128 px, MuJoCo's 4-sample
//! anti-aliasing against none moved the reading of a near-neutral face by AU5 +0.05, AU12 +0.04
//! and AU25 +0.05, and at 96 px its reading of the neutral face by up to 0.09 (the EDM checked
//! in before the fix; `etm_cmd`'s test). So wherever the twin's images are read against a dataset's (the
//! neutral reference that makes ETM-INV's targets relative, the closed loop, the imitation's
//! reading of the twin), the twin renders the way the dataset did. ETM-INV records the
//! observation it was trained on in its `targets.json`, so a folder of checked-in models
//! carries it without its dataset.

use facetwin_recordings::{Dataset, StatusFilter};
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// Image size and anti-aliasing of a dataset's frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Observation {
    /// Width and height of the square frames.
    pub size_px: u32,
    /// MuJoCo's `offsamples` (0 = no anti-aliasing).
    pub antialias_samples: u32,
}

impl Observation {
    /// How `ds` was rendered: its first frame's size (224 px if it has none) and the
    /// anti-aliasing in its manifest (0 if the manifest has none: datasets from before the
    /// setting existed were rendered without it, and imported real datasets have no renderer).
    pub fn of_dataset(ds: &Dataset) -> Result<Self> {
        let size_px = ds
            .metadata(StatusFilter::All)
            .next()
            .transpose()?
            .map_or(224, |m| m.sample.camera.width_px);
        let antialias_samples = ds.manifest().config["antialias_samples"]
            .as_u64()
            .map_or(0, |s| s.min(u64::from(u32::MAX)) as u32);
        Ok(Self {
            size_px,
            antialias_samples,
        })
    }

    /// Makes the twin render like this observation from now on; renders at
    /// [`Observation::size_px`] are then the dataset's frames.
    pub fn apply(&self, twin: &mut facetwin_sim::FaceSim) {
        twin.set_antialias_samples(self.antialias_samples);
    }
}
