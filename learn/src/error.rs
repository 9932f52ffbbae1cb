//! The crate's one error type, [`LearnError`], and the few helpers that build it.
//!
//! The errors of the crates below pass through unchanged (`#[from]`). Bad input says what was
//! expected and what came ([`LearnError::Invalid`]); a failed file operation is named by its
//! caller's context (`cannot read PATH`). Where a step can fail in
//! several ways, the caller says what it was doing ([`Context::context`]): the message is the
//! step, and the cause stays the error's `source()`, so a user reads the whole chain on one line.

use std::fmt::Display;

use facetwin_collect::CollectError;
use facetwin_instruments::InstrumentsError;
use facetwin_judging::JudgingError;
use facetwin_mjcf::MjcfError;
use facetwin_models::ModelsError;
use facetwin_recordings::RecordingsError;
use facetwin_sim::SimError;
use facetwin_twin::TwinError;

/// Result alias of this crate.
pub type Result<T, E = LearnError> = std::result::Result<T, E>;

/// Everything that can go wrong in facetwin-learn.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Models(#[from] ModelsError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
    /// Boxed: the recordings', collection's and twin's errors are large, and every `Result` of
    /// this crate would carry their size.
    #[error(transparent)]
    Recordings(Box<RecordingsError>),
    #[error(transparent)]
    Collect(Box<CollectError>),
    #[error(transparent)]
    Twin(Box<TwinError>),
    #[error(transparent)]
    Instruments(#[from] InstrumentsError),
    #[error(transparent)]
    Judging(#[from] JudgingError),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A file operation without a path of its own (the caller's context names it).
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// An input, option or file content out of range or malformed; the message says what was
    /// expected and what came.
    #[error("{0}")]
    Invalid(String),
    /// What was being done when `source` happened.
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl From<RecordingsError> for LearnError {
    fn from(e: RecordingsError) -> Self {
        LearnError::Recordings(Box::new(e))
    }
}

impl From<CollectError> for LearnError {
    fn from(e: CollectError) -> Self {
        LearnError::Collect(Box::new(e))
    }
}

impl From<TwinError> for LearnError {
    fn from(e: TwinError) -> Self {
        LearnError::Twin(Box::new(e))
    }
}

impl LearnError {
    /// Bad input: `message` says what was expected and what came.
    pub fn invalid(message: impl Display) -> Self {
        LearnError::Invalid(message.to_string())
    }
}

/// Says what was being done when an error happened (the message of [`LearnError::Context`]).
pub trait Context<T> {
    fn context<C: Display>(self, context: C) -> Result<T>;
    fn with_context<C: Display, F: FnOnce() -> C>(self, context: F) -> Result<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> Context<T> for std::result::Result<T, E> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.map_err(|e| LearnError::Context {
            context: context.to_string(),
            source: Box::new(e),
        })
    }
    fn with_context<C: Display, F: FnOnce() -> C>(self, context: F) -> Result<T> {
        self.map_err(|e| LearnError::Context {
            context: context().to_string(),
            source: Box::new(e),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.ok_or_else(|| LearnError::invalid(context))
    }
    fn with_context<C: Display, F: FnOnce() -> C>(self, context: F) -> Result<T> {
        self.ok_or_else(|| LearnError::invalid(context()))
    }
}

/// A [`LearnError::Invalid`] from a format string and its arguments, or from any `Display`.
macro_rules! invalid {
    ($msg:literal $(,)?) => {
        $crate::error::LearnError::invalid(format!($msg))
    };
    ($msg:literal, $($arg:tt)+) => {
        $crate::error::LearnError::invalid(format!($msg, $($arg)+))
    };
    ($err:expr $(,)?) => {
        $crate::error::LearnError::invalid($err)
    };
}

/// Returns [`invalid!`]'s error.
macro_rules! bail {
    ($($arg:tt)+) => {
        return Err($crate::error::invalid!($($arg)+))
    };
}

/// Returns [`invalid!`]'s error unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)+) => {
        if !$cond {
            return Err($crate::error::invalid!($($arg)+));
        }
    };
}

pub(crate) use {bail, ensure, invalid};
