//! pyo3 bindings: the only place that knows about Python. Each submodule registers the
//! functions and classes of one pure-Rust module; `errors` maps [`crate::ToolError`] to Python.

mod arrays;
mod descriptor;
mod errors;
mod geometry;
mod mapping;
mod outcomes;
mod params;
mod planning;

use pyo3::prelude::*;

/// Whether the interpreter has a pending signal whose handler raises (Ctrl-C): the check that
/// [`detach`] installs for the long loops of the cores.
fn signal_pending() -> bool {
    Python::attach(|py| py.check_signals().is_err())
}

/// `py.detach(f)`, with the GIL released, and with long loops inside `f` stopping with
/// [`crate::ToolError::Interrupted`] (KeyboardInterrupt in Python) when a signal arrives.
pub(crate) fn detach<T, F>(py: Python<'_>, f: F) -> T
where
    F: Send + FnOnce() -> T,
    T: Send,
{
    py.detach(|| crate::interrupt::with_check(signal_pending, f))
}

/// Registers everything in `rust_tools._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    geometry::register(m)?;
    descriptor::register(m)?;
    mapping::register(m)?;
    planning::register(m)?;
    params::register(m)?;
    outcomes::register(m)?;
    Ok(())
}
