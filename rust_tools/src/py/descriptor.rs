//! Bindings of `crate::geometry::descriptor`.

use pyo3::prelude::*;

/// Registers the descriptor functions.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
