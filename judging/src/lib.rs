//! # facetwin-judging: the twin's face judged from outside
//!
//! **For:** measuring what the twin's face shows with instruments nothing in facetwin trained on
//! (`facetwin-instruments`: dlib's 68-point detector, the FER-2013 expression classifier):
//! - [`perceived`]: per facial actuator at full command, how far the detector's landmarks of its
//!   region move against the detector's own noise floor, beside the skin's motion in the twin;
//! - [`expressions`]: the expression presets and a random-command sweep read by the classifier;
//! - [`faces`]: any set of face pictures of known expression (the human inputs of `eval imitation`
//!   and the twin's imitations of them) read by the classifier, with intervals over identities.
//!
//! Both settle every command from the same neutral rest, so a reading depends on the command alone,
//! and both return typed reports (serde) that the CLI writes as JSON and draws.
//!
//! **Not for:** training or choosing anything on test data; drawing (the CLI draws the reports);
//! the imitation pipeline itself (that lives with the learning side; only its pictures are judged here).

pub mod error;
pub mod expressions;
pub mod faces;
pub mod observe;
pub mod perceived;
pub mod regions;

pub use error::{JudgingError, Result};
