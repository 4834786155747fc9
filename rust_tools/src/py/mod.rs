//! pyo3 bindings: the only place that knows about Python. Each submodule registers the
//! functions and classes of one pure-Rust module; `errors` maps [`crate::ToolError`] to Python.

mod arrays;
mod descriptor;
mod errors;
mod geometry;
mod mapping;
mod planning;

use pyo3::prelude::*;

/// Registers everything in `rust_tools._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    geometry::register(m)?;
    descriptor::register(m)?;
    mapping::register(m)?;
    planning::register(m)?;
    Ok(())
}
