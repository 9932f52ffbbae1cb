//! facetwin-learn: learning the face's mappings and measuring them.
//!
//! What it is for (the learning side of the paper, on the twin's data):
//! - human faces: [`faces`] (`faces generate`: the head model's synthetic faces), [`import`] (real
//!   photographs with landmark files), [`prototype_set`] (a prototype set read back),
//!   [`face_crop`] (a photograph framed as the EDM's training faces were);
//! - training: [`edm`] (the EDM's data, training run, reading of pictures), [`edm_calibrate`] and
//!   [`human_neutral`] (the EDM's reading of a neutral human face), [`fit`] (the head model's
//!   landmark fit of a twin dataset), [`collected`] (the targets of a detector-labelled
//!   collection, a real robot's: its neutral read through the same detector), [`etm`] (ETM-INV and
//!   ETM on a twin dataset);
//! - human → robot: [`transfer`] (e → command: gain, ETM, refinement), [`mapping_choice`] (its
//!   settings chosen on validation), [`imitate`] (picture → EDM → ETM → any `FaceBus`);
//! - measuring: [`eval`] (Tables I and II), [`table3`] (Table III), [`eval_imitation`] (human →
//!   robot, by our EDM and by the outside judge), [`eval_perceived`] and [`eval_expressions`]
//!   (the twin's face through the outside instruments), [`detect`] (the 68-point detector over
//!   pictures and datasets), [`experiment`] (sim-to-real), [`paper`] (every table in one
//!   resumable run), [`results_page`] (`docs/results.md`: every table of that run on one page);
//! - [`plot`]: every figure (plotters: charts, contact sheets); [`sheet`] the contact sheet of
//!   the twin's expressions and actuators.
//!
//! What it is not for: command-line parsing (the `facetwin` binary turns its arguments into the
//! option structs here, and prints), collecting data or fitting the twin (`facetwin-collect`),
//! the networks themselves (`facetwin-models`), the instruments (`facetwin-instruments`,
//! `facetwin-judging`). One error type, [`LearnError`]; no `anyhow`, no clap.

pub mod collected;
pub mod detect;
pub mod edm;
pub mod edm_calibrate;
pub mod error;
pub mod etm;
pub mod eval;
pub mod eval_expressions;
pub mod eval_imitation;
pub mod eval_perceived;
pub mod experiment;
pub mod face_crop;
pub mod faces;
pub mod fit;
pub mod human_neutral;
pub mod image;
pub mod imitate;
pub mod import;
pub mod mapping_choice;
pub mod paper;
pub mod plot;
pub mod prototype_set;
pub mod results_page;
pub mod retrainings;
pub mod sheet;
pub mod table3;
pub mod transfer;

pub use error::{LearnError, Result};
