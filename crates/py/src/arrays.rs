//! NumPy arrays in and out, with shape and finiteness checks that name the argument.

use numpy::ndarray::Array2;
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLikeDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::value_err;

/// A float array of any shape, copied in logical (C) order, with its shape.
pub struct Floats {
    pub data: Vec<f64>,
    pub shape: Vec<usize>,
}

/// Reads `obj` (an ndarray or anything `numpy.asarray` takes) as float64.
pub fn floats(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Floats> {
    let a: PyArrayLikeDyn<'_, f64, AllowTypeChange> = obj
        .extract()
        .map_err(|e| value_err(format!("{name}: expected an array of numbers ({e})")))?;
    let shape = a.shape().to_vec();
    let data = match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    };
    Ok(Floats { data, shape })
}

fn shape_str(s: &[usize]) -> String {
    format!(
        "({})",
        s.iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
            + if s.len() == 1 { "," } else { "" }
    )
}

fn check_finite(name: &str, v: &[f64]) -> PyResult<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(value_err(format!(
            "{name}: entry {i} is not finite ({})",
            v[i]
        ))),
        None => Ok(()),
    }
}

/// A vector of exactly `n` finite numbers.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<Vec<f64>> {
    let f = floats(obj, name)?;
    if f.shape.len() != 1 || f.shape[0] != n {
        return Err(value_err(format!(
            "{name}: expected shape ({n},), got {}",
            shape_str(&f.shape)
        )));
    }
    check_finite(name, &f.data)?;
    Ok(f.data)
}

/// A batch of row vectors of length `n`: shape (n,) (one row, `false`) or (N, n) (`true`).
pub fn rows(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<(Vec<f64>, usize, bool)> {
    let f = floats(obj, name)?;
    let (count, batched) = match f.shape.as_slice() {
        [m] if *m == n => (1, false),
        [k, m] if *m == n => (*k, true),
        _ => {
            return Err(value_err(format!(
                "{name}: expected shape ({n},) or (N, {n}), got {}",
                shape_str(&f.shape)
            )))
        }
    };
    check_finite(name, &f.data)?;
    Ok((f.data, count, batched))
}

/// A matrix of shape (r, c) with finite entries.
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str, r: usize, c: usize) -> PyResult<Vec<f64>> {
    let f = floats(obj, name)?;
    if f.shape != [r, c] {
        return Err(value_err(format!(
            "{name}: expected shape ({r}, {c}), got {}",
            shape_str(&f.shape)
        )));
    }
    check_finite(name, &f.data)?;
    Ok(f.data)
}

pub fn vec1<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    v.into_pyarray(py)
}

/// A row-major (r, c) array.
pub fn vec2<'py>(py: Python<'py>, v: Vec<f64>, r: usize, c: usize) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((r, c), v)
        .expect("length r·c")
        .into_pyarray(py)
}

/// A nalgebra matrix as a (rows, cols) array.
pub fn mat<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let (r, c) = m.shape();
    let mut v = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            v.push(m[(i, j)]);
        }
    }
    vec2(py, v, r, c)
}

/// Stacks equal-length vectors as the rows of an array.
pub fn stack<'py>(
    py: Python<'py>,
    vs: &[nalgebra::DVector<f64>],
    n: usize,
) -> Bound<'py, PyArray2<f64>> {
    let mut v = Vec::with_capacity(vs.len() * n);
    for x in vs {
        v.extend_from_slice(x.as_slice());
    }
    vec2(py, v, vs.len(), n)
}
