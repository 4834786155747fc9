//! The one error type of the crate. Pure-Rust modules return [`ToolError`]; the bindings in
//! `crate::py` map each variant to a class of the Python exception tree rooted at
//! `rust_tools.RustToolsError`.

use thiserror::Error;

/// Everything that can go wrong inside `rust_tools`.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ToolError {
    /// An array has the wrong number of dimensions, the wrong length or mismatched sizes.
    #[error("shape error: {0}")]
    Shape(String),
    /// A value is out of its domain: NaN or infinite entries, a negative weight, a bad parameter.
    #[error("invalid value: {0}")]
    Value(String),
    /// Input that is well-formed but carries too little information (collinear points, empty sets).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// A map snapshot or tile that cannot be restored (unknown hash, corrupt bytes).
    #[error("snapshot error: {0}")]
    Snapshot(String),
    /// Long work stopped because the caller asked (see [`crate::interrupt`]).
    #[error("interrupted")]
    Interrupted,
}

/// Result alias used across the crate.
pub type ToolResult<T> = Result<T, ToolError>;

impl ToolError {
    /// Shorthand for [`ToolError::Shape`].
    pub fn shape(msg: impl Into<String>) -> Self {
        Self::Shape(msg.into())
    }
    /// Shorthand for [`ToolError::Value`].
    pub fn value(msg: impl Into<String>) -> Self {
        Self::Value(msg.into())
    }
    /// Shorthand for [`ToolError::Degenerate`].
    pub fn degenerate(msg: impl Into<String>) -> Self {
        Self::Degenerate(msg.into())
    }
}

/// Fails with [`ToolError::Value`] if any entry is NaN or infinite.
pub fn ensure_finite(name: &str, values: impl IntoIterator<Item = f64>) -> ToolResult<()> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(ToolError::value(format!("{name}: entry {i} is not finite ({v})")));
        }
    }
    Ok(())
}
