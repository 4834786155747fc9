//! `rust_tools`: geometry, mapping and planning for the LG-VLN agent.
//!
//! The pure-Rust cores live in [`geometry`], [`mapping`] and [`planning`] and know nothing of
//! Python; `py` holds the pyo3 bindings only ([`interrupt`] lets long loops stop on Ctrl-C
//! without knowing Python). This file only wires modules together.

pub mod error;
pub mod geometry;
pub mod interrupt;
pub mod mapping;
pub mod planning;
mod py;

pub use error::{ToolError, ToolResult};

use pyo3::prelude::*;

/// The compiled module `rust_tools._core`; the Python package `rust_tools` re-exports it.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    py::register(m)
}
