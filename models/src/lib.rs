//! # facetwin-models: the learning side of the face pipeline
//!
//! **For:** the morphable head model with FLAME's interface ([`head`]): an embedded synthetic
//! default built from the twin's own face ([`embedded`]) and a loader for real FLAME files
//! converted to `.npz` ([`flame`]); landmark fitting of `(e, p, m)` by Levenberg-Marquardt
//! ([`fit`]); the metrics of the paper's tables ([`metrics`]: CV, MSE/MAE, t-SNE). The EDM ([`edm`], [`edm_train`]: ResNet + head-model landmark loss, burn on the `flex` CPU backend) learns `(e, p, m)` from images, one network or the mean of several ([`edm_ensemble`]); ETM-INV and ETM ([`etm`], with the fused CPU Adam step of [`adam`]) map commands to expressions and back; [`refine`] improves one ETM command by gradient steps through the frozen ETM-INV; [`artefacts`] types the ETM-INV's and the ETM's folders (one reader and one writer each).
//!
//! **Not for:** simulation, rendering or datasets (those are `sim` and `recordings`); nothing here
//! talks to a bus. Depends on `mjcf` (the face description and the landmark scheme) and `lsq` (the
//! Levenberg-Marquardt iterations of the landmark fit, shared with `identify`) only.
//!
//! Units: metres and radians; the twin's head frame (x out of the face, y to its left, z up).

pub mod adam;
pub mod artefacts;
pub mod edm;
pub mod edm_ensemble;
pub mod edm_train;
pub mod embedded;
pub mod error;
pub mod etm;
pub mod expression_detail;
pub mod fit;
pub mod flame;
pub mod head;
pub mod metrics;
pub mod npy;
pub mod population;
pub mod refine;
pub mod split;
pub mod tensors;
pub mod weights_file;

pub use embedded::{ACTION_UNITS, au_index, embedded};
pub use error::{ModelsError, Result};
pub use fit::{FitOptions, FitResult, Fitter};
pub use head::{HeadModel, HeadParams, LandmarkEmbedding, Pose};
pub use split::{Split, split_of};
