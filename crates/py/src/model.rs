//! `lcsrl.Lcs`: a learned LCS (its parameters Θ), `model.json` in and out, LCP prediction,
//! the violation loss and its gradient over arrays of transitions.

use std::path::PathBuf;

use lcs::{Dataset, LcsDims, LcsParams, VioConfig};
use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::arrays::{mat, rows, vec1, vec2, vector};
use crate::errors::{lcs_err, value_err};

/// A linear complementarity system (paper eq. 1) and its learnable parameters Θ:
///
///     x' = A x + B u + C λ + d,   0 <= λ ⟂ D x + E u + F λ + c >= 0,
///     F  = G Gᵀ + s·I + H − Hᵀ.
///
/// Θ is the flat vector A, B, C, d, D, E, G, H (and c when learned), each matrix row-major:
/// the layout of `theta`, of every gradient and of the MPC's VJP.
#[pyclass(name = "Lcs", module = "lcsrl")]
#[derive(Clone)]
pub struct PyLcs {
    pub params: LcsParams,
}

/// Two arrays (x', λ).
type Pair<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>);

/// The violation loss's settings (paper eq. 2) from keyword arguments.
fn vio_config(xi: Option<f64>, gamma: Option<f64>) -> PyResult<VioConfig> {
    let d = VioConfig::default();
    let cfg = VioConfig {
        xi: xi.unwrap_or(d.xi),
        gamma: gamma.unwrap_or(d.gamma),
        ..d
    };
    cfg.validate().map_err(lcs_err)?;
    Ok(cfg)
}

impl PyLcs {
    pub fn dims(&self) -> LcsDims {
        self.params.dims()
    }

    /// Transitions from three arrays (N, nx), (N, nu), (N, nx) (or one row each).
    fn dataset(
        &self,
        x: &Bound<'_, PyAny>,
        u: &Bound<'_, PyAny>,
        x_next: &Bound<'_, PyAny>,
    ) -> PyResult<Dataset> {
        let LcsDims { nx, nu, .. } = self.dims();
        let (xs, n, _) = rows(x, "x", nx)?;
        let (us, nu_rows, _) = rows(u, "u", nu)?;
        let (xn, nn, _) = rows(x_next, "x_next", nx)?;
        if nu_rows != n || nn != n {
            return Err(value_err(format!(
                "x, u and x_next must have the same number of rows: {n}, {nu_rows}, {nn}"
            )));
        }
        if n == 0 {
            return Err(value_err("no transitions (N = 0)"));
        }
        let mut data = Dataset::empty(nx, nu);
        for k in 0..n {
            data.push(
                &xs[k * nx..(k + 1) * nx],
                &us[k * nu..(k + 1) * nu],
                &xn[k * nx..(k + 1) * nx],
            )
            .map_err(lcs_err)?;
        }
        Ok(data)
    }
}

/// The largest nx, nu or nλ `Lcs.random` makes (a bigger one would abort the interpreter on
/// allocation rather than raise).
const MAX_DIM: usize = 1000;

#[pymethods]
impl PyLcs {
    /// Parameters of the given dimensions, every entry of Θ uniform in ±`scale` (the
    /// baseline's initialisation; `scale=0` gives zeros), drawn from `seed`.
    #[staticmethod]
    #[pyo3(signature = (nx=9, nu=6, nl=5, *, s=0.1, learn_c=false, scale=1e-3, seed=0))]
    fn random(
        nx: usize,
        nu: usize,
        nl: usize,
        s: f64,
        learn_c: bool,
        scale: f64,
        seed: u64,
    ) -> PyResult<Self> {
        if nx == 0 || nu == 0 || nl == 0 {
            return Err(value_err(format!(
                "dimensions must be positive: nx={nx}, nu={nu}, nl={nl}"
            )));
        }
        for (name, n) in [("nx", nx), ("nu", nu), ("nl", nl)] {
            if n > MAX_DIM {
                return Err(value_err(format!(
                    "{name} = {n}: at most {MAX_DIM} (the model's matrices grow with its square)"
                )));
            }
        }
        // s > 0 as a model file needs (F = G Gᵀ + s·I + H − Hᵀ must stay positive definite).
        if !(s.is_finite() && s > 0.0) {
            return Err(value_err(format!("s = {s}: must be positive and finite")));
        }
        if !(scale.is_finite() && scale >= 0.0) {
            return Err(value_err(format!(
                "scale = {scale}: must be finite and non-negative"
            )));
        }
        let dims = LcsDims { nx, nu, nl };
        let params = if scale == 0.0 {
            LcsParams::zeros(dims, s, learn_c)
        } else {
            LcsParams::random(dims, s, learn_c, scale, seed)
        };
        Ok(Self { params })
    }

    /// Reads a `model.json` (as written by `lcsrl train` or `save`).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            params: LcsParams::load(&path).map_err(lcs_err)?,
        })
    }

    /// Parses the text of a `model.json`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            params: LcsParams::from_json(text).map_err(lcs_err)?,
        })
    }

    /// Writes the model as `model.json` (atomically) into an existing folder.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(d) = dir.filter(|d| !d.is_dir()) {
            return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                "Lcs.save({}): no folder {} (create it first)",
                path.display(),
                d.display()
            )));
        }
        self.params.save(&path).map_err(lcs_err)
    }

    /// The `model.json` text.
    fn to_json(&self) -> String {
        self.params.to_json()
    }

    #[getter]
    fn nx(&self) -> usize {
        self.dims().nx
    }
    #[getter]
    fn nu(&self) -> usize {
        self.dims().nu
    }
    #[getter]
    fn nl(&self) -> usize {
        self.dims().nl
    }
    /// The shift s of F = G Gᵀ + s·I + H − Hᵀ.
    #[getter]
    fn s(&self) -> f64 {
        self.params.s
    }
    /// Whether c is part of Θ.
    #[getter]
    fn learn_c(&self) -> bool {
        self.params.learn_c
    }
    /// Length of Θ.
    #[getter]
    fn n_params(&self) -> usize {
        self.params.n_params()
    }

    /// Θ as a flat float64 array (a copy).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.params.theta())
    }

    /// Sets Θ (length `n_params`, finite).
    #[setter(theta)]
    fn set_theta_attr(&mut self, theta: &Bound<'_, PyAny>) -> PyResult<()> {
        let th = vector(theta, "theta", self.params.n_params())?;
        self.params.set_theta(&th).map_err(lcs_err)
    }

    /// A copy of this model with Θ replaced.
    fn with_theta(&self, theta: &Bound<'_, PyAny>) -> PyResult<Self> {
        let mut out = self.clone();
        out.set_theta_attr(theta)?;
        Ok(out)
    }

    /// The blocks of Θ by name (`A`, `B`, `C`, `d`, `D`, `E`, `G`, `H`, `c`) with their
    /// offsets and lengths in Θ: `{name: (offset, length)}`.
    fn theta_layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let mut off = 0;
        for (name, len) in self.params.block_lens() {
            d.set_item(name, (off, len))?;
            off += len;
        }
        Ok(d)
    }

    /// The assembled matrices: `A`, `B`, `C`, `d`, `D`, `E`, `F`, `c` (and `G`, `H`).
    fn matrices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.params.to_lcs();
        let d = PyDict::new(py);
        d.set_item("A", mat(py, &l.a))?;
        d.set_item("B", mat(py, &l.b))?;
        d.set_item("C", mat(py, &l.c))?;
        d.set_item("d", vec1(py, l.d.as_slice().to_vec()))?;
        d.set_item("D", mat(py, &l.dd))?;
        d.set_item("E", mat(py, &l.e))?;
        d.set_item("F", mat(py, &l.f))?;
        d.set_item("c", vec1(py, l.lcp_c.as_slice().to_vec()))?;
        d.set_item("G", mat(py, &self.params.g))?;
        d.set_item("H", mat(py, &self.params.h))?;
        Ok(d)
    }

    /// One LCS step for each row: λ solves the LCP exactly (Lemke), x' = A x + B u + C λ + d.
    /// `x` is (nx,) or (N, nx), `u` (nu,) or (N, nu); returns `(x_next, lam)` of the same
    /// batching. Raises `ValueError` on wrong shapes or non-finite entries, `SolveError`
    /// when an LCP has no solution.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Pair<'py>> {
        let LcsDims { nx, nu, nl } = self.dims();
        let (xs, n, bx) = rows(x, "x", nx)?;
        let (us, m, bu) = rows(u, "u", nu)?;
        if n != m || bx != bu {
            return Err(value_err(format!(
                "x and u must have the same batching: x has {n} row(s), u has {m}"
            )));
        }
        let lcs = self.params.to_lcs();
        type Steps = Vec<(DVector<f64>, DVector<f64>)>;
        let out: Result<Steps, lcs::LcsError> = py.detach(|| {
            (0..n)
                .into_par_iter()
                .map(|k| {
                    lcs.predict(
                        &DVector::from_column_slice(&xs[k * nx..(k + 1) * nx]),
                        &DVector::from_column_slice(&us[k * nu..(k + 1) * nu]),
                    )
                })
                .collect()
        });
        let out = out.map_err(lcs_err)?;
        let mut xn = Vec::with_capacity(n * nx);
        let mut lam = Vec::with_capacity(n * nl);
        for (a, b) in &out {
            xn.extend_from_slice(a.as_slice());
            lam.extend_from_slice(b.as_slice());
        }
        if bx {
            Ok((
                vec2(py, xn, n, nx).into_any(),
                vec2(py, lam, n, nl).into_any(),
            ))
        } else {
            Ok((vec1(py, xn).into_any(), vec1(py, lam).into_any()))
        }
    }

    /// The mean violation loss (paper eq. 2) over the transitions (x, u, x_next), arrays of
    /// shape (N, nx), (N, nu), (N, nx). `xi` and `gamma` default to the baseline's 1e-2, 1e-1.
    #[pyo3(signature = (x, u, x_next, *, xi=None, gamma=None))]
    fn violation_loss(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        u: &Bound<'_, PyAny>,
        x_next: &Bound<'_, PyAny>,
        xi: Option<f64>,
        gamma: Option<f64>,
    ) -> PyResult<f64> {
        let cfg = vio_config(xi, gamma)?;
        let data = self.dataset(x, u, x_next)?;
        let lcs = self.params.to_lcs();
        py.detach(|| lcs::violation_loss(&lcs, &data, &cfg))
            .map_err(lcs_err)
    }

    /// The mean violation loss (eq. 2) and its gradient dL/dΘ (layout of `theta`).
    #[pyo3(signature = (x, u, x_next, *, xi=None, gamma=None))]
    fn violation_loss_and_grad<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        x_next: &Bound<'py, PyAny>,
        xi: Option<f64>,
        gamma: Option<f64>,
    ) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        let cfg = vio_config(xi, gamma)?;
        let data = self.dataset(x, u, x_next)?;
        let params = &self.params;
        let (l, g) = py
            .detach(|| lcs::violation_loss_and_grad(params, &data, &cfg))
            .map_err(lcs_err)?;
        Ok((l, vec1(py, g)))
    }

    fn __repr__(&self) -> String {
        let LcsDims { nx, nu, nl } = self.dims();
        format!(
            "Lcs(nx={nx}, nu={nu}, nl={nl}, s={}, learn_c={}, n_params={})",
            self.params.s,
            if self.params.learn_c { "True" } else { "False" },
            self.params.n_params()
        )
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.params == other.params
    }

    /// pickle and copy: rebuilt from its `model.json` text (exact: the JSON round-trips f64s).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((
            py.get_type::<PyLcs>().getattr("from_json")?,
            (self.params.to_json(),),
        ))
    }
}
