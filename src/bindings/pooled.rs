//! numpy arrays over buffers of [`crate::buffer_pool`]: the array's base is a
//! `PooledBuffer` that owns the Rust `Vec` and gives it back to the pool when numpy frees
//! the array (its last view gone), so the next frame of the same size reuses the memory
//! instead of faulting in and zeroing fresh pages. Small buffers are simply freed (the
//! pool's policy).

use crate::buffer_pool::{self, Pooled};
use numpy::ndarray::ArrayView1;
use numpy::{Element, IxDyn, PyArray1, PyArrayMethods};
use pyo3::prelude::*;

/// The owner of an array's memory (its `.base`); nothing to call from Python.
#[pyclass(module = "spheremap._core", frozen)]
pub(super) struct PooledBuffer {
    data: Data,
}

pub(super) enum Data {
    F32(Vec<f32>),
    Bool(Vec<bool>),
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        match &mut self.data {
            Data::F32(v) => buffer_pool::give(std::mem::take(v)),
            Data::Bool(v) => buffer_pool::give(std::mem::take(v)),
        }
    }
}

/// Element types with a pooled array form.
pub(super) trait PooledElement: Pooled + Element {
    fn wrap(v: Vec<Self>) -> Data;
    fn slice(d: &Data) -> &[Self];
}

impl PooledElement for f32 {
    fn wrap(v: Vec<Self>) -> Data {
        Data::F32(v)
    }
    fn slice(d: &Data) -> &[Self] {
        match d {
            Data::F32(v) => v,
            Data::Bool(_) => &[],
        }
    }
}

impl PooledElement for bool {
    fn wrap(v: Vec<Self>) -> Data {
        Data::Bool(v)
    }
    fn slice(d: &Data) -> &[Self] {
        match d {
            Data::Bool(v) => v,
            Data::F32(_) => &[],
        }
    }
}

/// `data` as a numpy array of `shape` (whose product is `data.len()`), without a copy.
pub(super) fn array<'py, T: PooledElement>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let owner = Bound::new(
        py,
        PooledBuffer {
            data: T::wrap(data),
        },
    )?;
    let view = ArrayView1::from(T::slice(&owner.get().data));
    // SAFETY: the array's base is `owner`, which owns the Vec and is frozen: the Vec is
    // neither moved nor reallocated while `owner` lives, and `owner` lives as long as the
    // array (numpy holds its reference as the base).
    let flat = unsafe { PyArray1::borrow_from_array(&view, owner.clone().into_any()) };
    Ok(flat.reshape(IxDyn(shape))?.into_any())
}

/// Frees the buffers the pool retains; returns the bytes freed.
#[pyfunction]
fn release_buffers() -> usize {
    buffer_pool::release()
}

/// The bytes the pool retains now, for reuse by the next frame of the same size.
#[pyfunction]
fn retained_buffer_bytes() -> usize {
    buffer_pool::retained_bytes()
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PooledBuffer>()?;
    m.add_function(wrap_pyfunction!(release_buffers, m)?)?;
    m.add_function(wrap_pyfunction!(retained_buffer_bytes, m)?)?;
    Ok(())
}
