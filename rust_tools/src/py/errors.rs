//! The Python exception tree, rooted at `RustToolsError`:
//!
//! ```text
//! RustToolsError(Exception)
//! ├── ShapeError(RustToolsError, ValueError)
//! ├── InvalidValueError(RustToolsError, ValueError)
//! ├── DegenerateInputError(RustToolsError, ValueError)
//! └── SnapshotError(RustToolsError)
//! ```
//!
//! Classes with two bases cannot come from `create_exception!`, so all are made with
//! `type(name, bases, ns)` once at import and kept in a process-wide cell.

use pyo3::exceptions::{PyException, PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

use crate::error::ToolError;

struct Tree {
    root: Py<PyType>,
    shape: Py<PyType>,
    value: Py<PyType>,
    degenerate: Py<PyType>,
    snapshot: Py<PyType>,
}

static TREE: PyOnceLock<Tree> = PyOnceLock::new();

fn make_class(py: Python<'_>, name: &str, doc: &str, bases: Vec<Bound<'_, PyAny>>) -> PyResult<Py<PyType>> {
    let ns = PyDict::new(py);
    ns.set_item("__module__", "rust_tools._core")?;
    ns.set_item("__doc__", doc)?;
    let bases = PyTuple::new(py, bases)?;
    let ty = py.get_type::<PyType>().call1((name, bases, ns))?;
    Ok(ty.cast_into::<PyType>()?.unbind())
}

fn tree(py: Python<'_>) -> PyResult<&Tree> {
    TREE.get_or_try_init(py, || {
        let exc = py.get_type::<PyException>().into_any();
        let val = py.get_type::<PyValueError>().into_any();
        let root = make_class(py, "RustToolsError", "Base class of every rust_tools error.", vec![exc])?;
        let r = root.bind(py).clone().into_any();
        Ok(Tree {
            shape: make_class(
                py,
                "ShapeError",
                "An array has the wrong number of dimensions, length or dtype layout.",
                vec![r.clone(), val.clone()],
            )?,
            value: make_class(
                py,
                "InvalidValueError",
                "A value is outside its domain (NaN, infinite, negative weight, bad parameter).",
                vec![r.clone(), val.clone()],
            )?,
            degenerate: make_class(
                py,
                "DegenerateInputError",
                "Well-formed input carrying too little information (too few or collinear points).",
                vec![r.clone(), val],
            )?,
            snapshot: make_class(
                py,
                "SnapshotError",
                "A map snapshot or tile that cannot be restored.",
                vec![r],
            )?,
            root,
        })
    })
}

/// Adds the exception classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let t = tree(py)?;
    for ty in [&t.root, &t.shape, &t.value, &t.degenerate, &t.snapshot] {
        let b = ty.bind(py);
        m.add(b.name()?, b)?;
    }
    Ok(())
}

impl From<ToolError> for PyErr {
    fn from(err: ToolError) -> PyErr {
        Python::attach(|py| {
            let t = match tree(py) {
                Ok(t) => t,
                Err(e) => return e,
            };
            let ty = match &err {
                ToolError::Shape(_) => &t.shape,
                ToolError::Value(_) => &t.value,
                ToolError::Degenerate(_) => &t.degenerate,
                ToolError::Snapshot(_) => &t.snapshot,
                ToolError::Interrupted => return PyKeyboardInterrupt::new_err("interrupted"),
            };
            PyErr::from_type(ty.bind(py).clone(), err.to_string())
        })
    }
}
