//! The core's [`Error`] mapped once onto the Python exception tree of `carfollow.errors`.

use pyo3::PyErr;

use crate::error::Error;

mod py {
    pyo3::import_exception!(carfollow.errors, ConfigError);
    pyo3::import_exception!(carfollow.errors, ActionError);
    pyo3::import_exception!(carfollow.errors, ShapeError);
    pyo3::import_exception!(carfollow.errors, StateError);
}

/// Converts a core error into the matching Python exception.
pub(crate) fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::OutOfRange { .. } | Error::Inconsistent { .. } | Error::Parse { .. } | Error::Data { .. } => {
            py::ConfigError::new_err(msg)
        }
        Error::NonFiniteAction { .. } => py::ActionError::new_err(msg),
        Error::Shape { .. } => py::ShapeError::new_err(msg),
        Error::State(_) => py::StateError::new_err(msg),
    }
}

/// A `carfollow.ShapeError` with its own message (array layout problems).
pub(crate) fn shape(msg: String) -> PyErr {
    py::ShapeError::new_err(msg)
}

/// `Result<T, Error>` into `PyResult<T>`.
pub(crate) trait IntoPy<T> {
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, Error> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(to_py)
    }
}
