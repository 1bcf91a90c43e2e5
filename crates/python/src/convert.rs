//! Arrays across the boundary: numpy in (any order, float32 converted), numpy out, and
//! Rust errors as `ValueError`.

use std::borrow::Cow;

use faer::{Mat, MatRef};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    AllowTypeChange, PyArray1, PyArray2, PyArray3, PyArrayLikeDyn, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// `ValueError` with the message of `err` and of its sources, outermost first (the one
/// line the CLI prints, without its file context).
pub(crate) fn value_error(err: &(dyn std::error::Error + 'static)) -> PyErr {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(e) = source {
        let inner = e.to_string();
        // thiserror variants often repeat their source's text in their own message.
        if !text.contains(&inner) {
            text.push_str(": ");
            text.push_str(&inner);
        }
        source = e.source();
    }
    PyValueError::new_err(text)
}

/// `ValueError` from a `Result` of any of the crates' errors, prefixed with `what`.
pub(crate) trait OrValueError<T> {
    fn or_value_error(self, what: &str) -> PyResult<T>;
}

impl<T, E: std::error::Error + 'static> OrValueError<T> for Result<T, E> {
    fn or_value_error(self, what: &str) -> PyResult<T> {
        self.map_err(|e| {
            let inner = value_error(&e);
            if what.is_empty() {
                inner
            } else {
                PyValueError::new_err(format!("{what}: {}", inner_text(&inner)))
            }
        })
    }
}

fn inner_text(err: &PyErr) -> String {
    Python::attach(|py| err.value(py).to_string())
}

/// A float64 array argument of the Python API, checked for its number of dimensions and
/// for finite values, named in every error.
pub(crate) struct Input<'py> {
    name: &'static str,
    array: PyReadonlyArrayDyn<'py, f64>,
}

impl<'py> Input<'py> {
    /// Converts `obj` (any array-like; float32 and integers are converted to float64) and
    /// checks that it has `ndim` dimensions.
    pub(crate) fn new(obj: &Bound<'py, PyAny>, name: &'static str, ndim: usize) -> PyResult<Self> {
        let like: PyArrayLikeDyn<'py, f64, AllowTypeChange> =
            obj.extract().map_err(|e: PyErr| {
                PyValueError::new_err(format!(
                    "`{name}`: not an array of numbers ({})",
                    e.value(obj.py())
                ))
            })?;
        let array = (*like).clone();
        let input = Input { name, array };
        if input.shape().len() != ndim {
            return Err(PyValueError::new_err(format!(
                "`{name}`: expected a {ndim}-D array ({}), found shape {:?}",
                match ndim {
                    1 => "(N,)",
                    2 => "(N, columns)",
                    _ => "(N, rows, columns)",
                },
                input.shape()
            )));
        }
        Ok(input)
    }

    pub(crate) fn shape(&self) -> &[usize] {
        self.array.shape()
    }

    /// The entries in C order: the array's own memory when it is C-contiguous, a copy
    /// otherwise (Fortran order, strided views). Not checked for finite values: for the
    /// library calls that check them themselves (naming the array and the sample), where
    /// a second pass over a large input would be the bindings' main overhead.
    pub(crate) fn unchecked_values(&self) -> Cow<'_, [f64]> {
        // ndarray's `to_slice` is C order only; numpy's `as_slice` also accepts Fortran
        // order, whose memory is the transpose.
        let view = self.array.as_array();
        match view.to_slice() {
            Some(slice) => Cow::Borrowed(slice),
            None => Cow::Owned(view.iter().copied().collect()),
        }
    }

    /// [`Input::unchecked_values`], refusing NaN and infinities.
    pub(crate) fn values(&self) -> PyResult<Cow<'_, [f64]>> {
        let values = self.unchecked_values();
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            let shape = self.shape();
            return Err(PyValueError::new_err(format!(
                "`{}`: entry {:?} is {}, not a finite number",
                self.name,
                unravel(i, shape),
                values[i]
            )));
        }
        Ok(values)
    }
}

fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut index = vec![0; shape.len()];
    for (k, &d) in shape.iter().enumerate().rev() {
        if d > 0 {
            index[k] = flat % d;
            flat /= d;
        }
    }
    index
}

/// A row-major `(rows, cols)` matrix argument, as a faer view.
pub(crate) struct Rows<'a> {
    pub(crate) values: Cow<'a, [f64]>,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
}

impl Rows<'_> {
    pub(crate) fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.values, self.rows, self.cols)
    }
}

/// A row-major `(len, rows, cols)` stack argument (Jacobians, projectors).
pub(crate) struct Blocks<'a> {
    pub(crate) values: Cow<'a, [f64]>,
    pub(crate) len: usize,
    pub(crate) rows: usize,
    pub(crate) cols: usize,
}

impl Blocks<'_> {
    pub(crate) fn view(&self) -> PyResult<nullspace_data::StackRef<'_>> {
        nullspace_data::StackRef::new(&self.values, self.len, self.rows, self.cols)
            .or_value_error("")
    }
}

impl<'py> Input<'py> {
    /// The values of a 2-D input.
    pub(crate) fn rows(&self) -> PyResult<Rows<'_>> {
        let (rows, cols) = (self.shape()[0], self.shape()[1]);
        Ok(Rows { values: self.values()?, rows, cols })
    }

    /// The values of a 2-D input for a library call that checks them (see
    /// [`Input::unchecked_values`]).
    pub(crate) fn unchecked_rows(&self) -> Rows<'_> {
        let (rows, cols) = (self.shape()[0], self.shape()[1]);
        Rows { values: self.unchecked_values(), rows, cols }
    }

    /// The values of a 3-D input for a library call that checks them.
    pub(crate) fn unchecked_blocks(&self) -> Blocks<'_> {
        let s = self.shape();
        Blocks { values: self.unchecked_values(), len: s[0], rows: s[1], cols: s[2] }
    }

    /// The values of a 3-D input.
    pub(crate) fn blocks(&self) -> PyResult<Blocks<'_>> {
        let s = self.shape();
        let (len, rows, cols) = (s[0], s[1], s[2]);
        Ok(Blocks { values: self.values()?, len, rows, cols })
    }
}

/// A 2-D argument, converted and checked.
pub(crate) fn matrix<'py>(obj: &Bound<'py, PyAny>, name: &'static str) -> PyResult<Input<'py>> {
    Input::new(obj, name, 2)
}

/// A 3-D argument, converted and checked.
pub(crate) fn stack<'py>(obj: &Bound<'py, PyAny>, name: &'static str) -> PyResult<Input<'py>> {
    Input::new(obj, name, 3)
}

/// The `group` argument: one integer per sample, or `None`.
pub(crate) fn groups(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<i64>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else { return Ok(None) };
    let like: numpy::PyArrayLike1<'_, i64, AllowTypeChange> =
        obj.extract().map_err(|e: PyErr| {
            PyValueError::new_err(format!(
                "`group`: expected a 1-D array of integers, one per sample ({})",
                e.value(obj.py())
            ))
        })?;
    Ok(Some(like.as_array().iter().copied().collect()))
}

/// An owned faer matrix as a `(rows, cols)` numpy array.
pub(crate) fn mat_out<'py>(py: Python<'py>, m: MatRef<'_, f64>) -> Bound<'py, PyArray2<f64>> {
    let a = Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]);
    PyArray2::from_owned_array(py, a)
}

/// An owned faer matrix, consumed (`mat_out` of its view).
pub(crate) fn owned_mat_out<'py>(py: Python<'py>, m: &Mat<f64>) -> Bound<'py, PyArray2<f64>> {
    mat_out(py, m.as_ref())
}

/// Row-major values as a `(rows, cols)` array.
pub(crate) fn rows_out<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let a = Array2::from_shape_vec((rows, cols), values).or_value_error("array shape")?;
    Ok(PyArray2::from_owned_array(py, a))
}

/// Row-major values as a `(len, rows, cols)` array.
pub(crate) fn blocks_out<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    shape: [usize; 3],
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let a = Array3::from_shape_vec((shape[0], shape[1], shape[2]), values)
        .or_value_error("array shape")?;
    Ok(PyArray3::from_owned_array(py, a))
}

/// A vector as a 1-D array.
pub(crate) fn vec_out<T: numpy::Element>(py: Python<'_>, values: Vec<T>) -> Bound<'_, PyArray1<T>> {
    PyArray1::from_owned_array(py, Array1::from_vec(values))
}
