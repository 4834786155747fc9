//! Bindings of `crate::planning`.

use pyo3::prelude::*;

/// Registers the planning functions.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
