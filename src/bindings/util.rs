//! Bindings of the core's process-level services: the worker pool's settings and state
//! ([`crate::util::threads`]). Nothing here starts the pool.

use super::{guard, to_py};
use crate::util::threads;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Sets the number of worker threads of the core's pool from the next parallel call on
/// (`None`: rayon's default, `RAYON_NUM_THREADS` or the CPUs available to the process).
#[pyfunction]
#[pyo3(signature = (n = None))]
fn set_num_threads(n: Option<i64>) -> PyResult<()> {
    guard(|| {
        let n = match n {
            None => None,
            Some(n) if n >= 1 => Some(usize::try_from(n).unwrap_or(usize::MAX)),
            Some(n) => {
                return Err(PyValueError::new_err(format!(
                    "set_num_threads needs n >= 1 (or None for the default), got {n}"
                )))
            }
        };
        threads::set_num_threads(n).map_err(to_py)
    })
}

/// The number of worker threads the next parallel call uses (does not start the pool).
#[pyfunction]
fn num_threads() -> PyResult<usize> {
    guard(|| Ok(threads::num_threads()))
}

/// Pins worker `i` to the `i`-th CPU of the process's affinity mask (`enable=False`: unpins),
/// from the next parallel call on. Returns the CPUs the workers will use: `[]` when off, or
/// when there are fewer allowed CPUs than workers.
#[pyfunction]
#[pyo3(signature = (enable = true))]
fn pin_workers(enable: bool) -> PyResult<Vec<usize>> {
    guard(|| Ok(threads::pin_workers(enable)))
}

/// The worker pool's state: `started` (this process has a running pool), `threads`,
/// `pinned_cpus`, `pid` (of the process that built it, None if not started) and
/// `rebuilt_after_fork`.
#[pyfunction]
fn thread_pool_info(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    guard(|| {
        let i = threads::info();
        let d = PyDict::new(py);
        d.set_item("started", i.started)?;
        d.set_item("threads", i.threads)?;
        d.set_item("pinned_cpus", i.pinned_cpus)?;
        d.set_item("pid", i.pid)?;
        d.set_item("rebuilt_after_fork", i.rebuilt_after_fork)?;
        Ok(d)
    })
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(set_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(pin_workers, m)?)?;
    m.add_function(wrap_pyfunction!(thread_pool_info, m)?)?;
    Ok(())
}
