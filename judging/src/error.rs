//! The crate's one error type.

pub type Result<T, E = JudgingError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum JudgingError {
    #[error(transparent)]
    Sim(#[from] facetwin_sim::SimError),
    #[error(transparent)]
    Instruments(#[from] facetwin_instruments::InstrumentsError),
    /// The twin did not come to rest under a command.
    #[error("{what}: the pose did not settle within {steps} steps")]
    NotSettled { what: String, steps: usize },
    /// The detector found no face where the evaluation needs one.
    #[error("{what}: the landmark detector finds no face in the {size_px} px render")]
    NoFace { what: String, size_px: u32 },
    /// An option out of its range.
    #[error("{what}: expected {expected}, got {got}")]
    BadOption {
        what: &'static str,
        expected: &'static str,
        got: String,
    },
}
