//! The error type of the analysis crate.

/// Why an analysis step could not run. Every message names the offending
/// input and, where it helps, the counts that were found.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// An argument is out of range or inconsistent (names the argument).
    #[error("{0}")]
    InvalidInput(String),
    /// Not enough samples of a class for the requested set or fold count.
    #[error("{0}")]
    TooFewSamples(String),
    /// A model was applied to data of another feature layout.
    #[error("{0}")]
    FeatureMismatch(String),
    /// The tessellation of a frame failed.
    #[error("geometry: {0}")]
    Geometry(#[from] vmsoft_geometry::GeometryError),
    /// A model file could not be parsed.
    #[error("model file: {0}")]
    Model(String),
    /// The caller asked a long computation to stop (names what stopped).
    #[error("interrupted: {0}")]
    Interrupted(String),
}

/// Shorthand for an [`AnalysisError::InvalidInput`].
pub(crate) fn invalid(message: impl Into<String>) -> AnalysisError {
    AnalysisError::InvalidInput(message.into())
}
