//! Bindings of `crate::mapping`.

use pyo3::prelude::*;

/// Registers the mapping classes and functions.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
