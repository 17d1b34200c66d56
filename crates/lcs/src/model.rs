//! The linear complementarity system (paper eq. 1) and its learnable parameters Θ.
//!
//! ```text
//! x' = A x + B u + C λ + d
//! 0 <= λ  ⟂  D x + E u + F λ + c >= 0
//! F  = G Gᵀ + s·I + H − Hᵀ          (P-matrix parameterisation, docs/reference.md §1)
//! ```
//!
//! [`LcsParams`] holds the learnable blocks (A, B, C, d, D, E, G, H, c) and maps to and from
//! the flat vector Θ; [`Lcs`] is the assembled model (with F) that prediction and the MPC use.
//! [`LcsGrad`] is a gradient with respect to the assembled matrices; [`LcsParams::pullback`]
//! turns it into dℓ/dΘ through F(G, H).

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::LcsError;

/// Dimensions of an LCS: state, input, complementarity variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LcsDims {
    pub nx: usize,
    pub nu: usize,
    pub nl: usize,
}

/// An assembled LCS (paper eq. 1). `dd` is the paper's D; `lcp_c` the paper's c.
#[derive(Clone, Debug, PartialEq)]
pub struct Lcs {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DVector<f64>,
    pub dd: DMatrix<f64>,
    pub e: DMatrix<f64>,
    pub f: DMatrix<f64>,
    pub lcp_c: DVector<f64>,
}

impl Lcs {
    pub fn dims(&self) -> LcsDims {
        LcsDims {
            nx: self.a.nrows(),
            nu: self.b.ncols(),
            nl: self.c.ncols(),
        }
    }

    /// Checks that every block has consistent dimensions and only finite entries.
    pub fn validate(&self) -> Result<(), LcsError> {
        let LcsDims { nx, nu, nl } = self.dims();
        let shapes: [(&str, &DMatrix<f64>, usize, usize); 6] = [
            ("A", &self.a, nx, nx),
            ("B", &self.b, nx, nu),
            ("C", &self.c, nx, nl),
            ("D", &self.dd, nl, nx),
            ("E", &self.e, nl, nu),
            ("F", &self.f, nl, nl),
        ];
        for (name, m, r, c) in shapes {
            if m.shape() != (r, c) {
                return Err(LcsError::Dimension(format!(
                    "{name} is {}x{}, expected {r}x{c} (nx={nx}, nu={nu}, nλ={nl})",
                    m.nrows(),
                    m.ncols()
                )));
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(LcsError::NonFinite(format!(
                    "{name}[{},{}] = {}",
                    i % r,
                    i / r,
                    m[i]
                )));
            }
        }
        for (name, v, n) in [("d", &self.d, nx), ("c", &self.lcp_c, nl)] {
            if v.len() != n {
                return Err(LcsError::Dimension(format!(
                    "{name} has length {}, expected {n}",
                    v.len()
                )));
            }
            if let Some(i) = v.iter().position(|v| !v.is_finite()) {
                return Err(LcsError::NonFinite(format!("{name}[{i}] = {}", v[i])));
            }
        }
        Ok(())
    }

    /// q = D x + E u + c, the LCP's offset at (x, u).
    pub fn lcp_offset(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        &self.dd * x + &self.e * u + &self.lcp_c
    }

    /// A x + B u + C λ + d.
    pub fn step_with(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        lam: &DVector<f64>,
    ) -> DVector<f64> {
        &self.a * x + &self.b * u + &self.c * lam + &self.d
    }
}

/// A gradient with respect to the assembled matrices of an [`Lcs`] (same shapes).
#[derive(Clone, Debug, PartialEq)]
pub struct LcsGrad {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DVector<f64>,
    pub dd: DMatrix<f64>,
    pub e: DMatrix<f64>,
    pub f: DMatrix<f64>,
    pub lcp_c: DVector<f64>,
}

impl LcsGrad {
    pub fn zeros(dims: LcsDims) -> Self {
        let LcsDims { nx, nu, nl } = dims;
        Self {
            a: DMatrix::zeros(nx, nx),
            b: DMatrix::zeros(nx, nu),
            c: DMatrix::zeros(nx, nl),
            d: DVector::zeros(nx),
            dd: DMatrix::zeros(nl, nx),
            e: DMatrix::zeros(nl, nu),
            f: DMatrix::zeros(nl, nl),
            lcp_c: DVector::zeros(nl),
        }
    }

    /// self += k · other.
    pub fn axpy(&mut self, k: f64, other: &LcsGrad) {
        self.a += k * &other.a;
        self.b += k * &other.b;
        self.c += k * &other.c;
        self.d += k * &other.d;
        self.dd += k * &other.dd;
        self.e += k * &other.e;
        self.f += k * &other.f;
        self.lcp_c += k * &other.lcp_c;
    }
}

/// The learnable parameters Θ of an LCS: A, B, C, d, D, E, G, H and (optionally) c.
#[derive(Clone, Debug, PartialEq)]
pub struct LcsParams {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DVector<f64>,
    pub dd: DMatrix<f64>,
    pub e: DMatrix<f64>,
    pub g: DMatrix<f64>,
    pub h: DMatrix<f64>,
    pub lcp_c: DVector<f64>,
    /// The fixed shift s in F = G Gᵀ + s·I + H − Hᵀ (docs/reference.md §1: 0.1).
    pub s: f64,
    /// Whether c is part of Θ (the baseline fixes c = 0).
    pub learn_c: bool,
}

/// Names of the blocks of Θ, in the order they are flattened.
pub const BLOCKS: [&str; 9] = ["A", "B", "C", "d", "D", "E", "G", "H", "c"];

impl LcsParams {
    /// All-zero parameters.
    pub fn zeros(dims: LcsDims, s: f64, learn_c: bool) -> Self {
        let LcsDims { nx, nu, nl } = dims;
        Self {
            a: DMatrix::zeros(nx, nx),
            b: DMatrix::zeros(nx, nu),
            c: DMatrix::zeros(nx, nl),
            d: DVector::zeros(nx),
            dd: DMatrix::zeros(nl, nx),
            e: DMatrix::zeros(nl, nu),
            g: DMatrix::zeros(nl, nl),
            h: DMatrix::zeros(nl, nl),
            lcp_c: DVector::zeros(nl),
            s,
            learn_c,
        }
    }

    /// The baseline's initialisation: every entry of Θ uniform in ±`scale` (docs/reference.md §1: 0.001).
    pub fn random(dims: LcsDims, s: f64, learn_c: bool, scale: f64, seed: u64) -> Self {
        let mut p = Self::zeros(dims, s, learn_c);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let theta: Vec<f64> = (0..p.n_params())
            .map(|_| rng.random_range(-scale..=scale))
            .collect();
        p.set_theta(&theta).expect("length matches");
        p
    }

    pub fn dims(&self) -> LcsDims {
        LcsDims {
            nx: self.a.nrows(),
            nu: self.b.ncols(),
            nl: self.c.ncols(),
        }
    }

    /// Number of entries of Θ.
    pub fn n_params(&self) -> usize {
        let LcsDims { nx, nu, nl } = self.dims();
        nx * nx
            + nx * nu
            + nx * nl
            + nx
            + nl * nx
            + nl * nu
            + 2 * nl * nl
            + if self.learn_c { nl } else { 0 }
    }

    /// Each block's name ([`BLOCKS`]) and length, in Θ's order ([`LcsParams::theta`]); c only
    /// when it is learned.
    pub fn block_lens(&self) -> Vec<(&'static str, usize)> {
        let LcsDims { nx, nu, nl } = self.dims();
        let lens = [
            nx * nx,
            nx * nu,
            nx * nl,
            nx,
            nl * nx,
            nl * nu,
            nl * nl,
            nl * nl,
            nl,
        ];
        let n = if self.learn_c { 9 } else { 8 };
        BLOCKS.iter().copied().zip(lens).take(n).collect()
    }

    /// F = G Gᵀ + s·I + H − Hᵀ.
    pub fn f(&self) -> DMatrix<f64> {
        let nl = self.g.nrows();
        &self.g * self.g.transpose() + DMatrix::identity(nl, nl) * self.s + &self.h
            - self.h.transpose()
    }

    /// The assembled LCS.
    pub fn to_lcs(&self) -> Lcs {
        Lcs {
            a: self.a.clone(),
            b: self.b.clone(),
            c: self.c.clone(),
            d: self.d.clone(),
            dd: self.dd.clone(),
            e: self.e.clone(),
            f: self.f(),
            lcp_c: self.lcp_c.clone(),
        }
    }

    /// The flat vector Θ: A, B, C, d, D, E, G, H, (c), each matrix row-major.
    pub fn theta(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.n_params());
        let mut push_m = |m: &DMatrix<f64>| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    out.push(m[(i, j)]);
                }
            }
        };
        push_m(&self.a);
        push_m(&self.b);
        push_m(&self.c);
        push_m(&DMatrix::from_column_slice(
            self.d.len(),
            1,
            self.d.as_slice(),
        ));
        push_m(&self.dd);
        push_m(&self.e);
        push_m(&self.g);
        push_m(&self.h);
        if self.learn_c {
            out.extend_from_slice(self.lcp_c.as_slice());
        }
        out
    }

    /// Sets every block from a flat Θ (the layout of [`LcsParams::theta`]).
    pub fn set_theta(&mut self, theta: &[f64]) -> Result<(), LcsError> {
        if theta.len() != self.n_params() {
            return Err(LcsError::Dimension(format!(
                "Θ has length {}, expected {}",
                theta.len(),
                self.n_params()
            )));
        }
        if let Some(i) = theta.iter().position(|v| !v.is_finite()) {
            return Err(LcsError::NonFinite(format!("Θ[{i}] = {}", theta[i])));
        }
        let mut k = 0;
        let mut take_m = |m: &mut DMatrix<f64>| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    m[(i, j)] = theta[k];
                    k += 1;
                }
            }
        };
        take_m(&mut self.a);
        take_m(&mut self.b);
        take_m(&mut self.c);
        let mut dm = DMatrix::from_column_slice(self.d.len(), 1, self.d.as_slice());
        take_m(&mut dm);
        self.d.copy_from_slice(dm.as_slice());
        take_m(&mut self.dd);
        take_m(&mut self.e);
        take_m(&mut self.g);
        take_m(&mut self.h);
        if self.learn_c {
            let nl = self.lcp_c.len();
            self.lcp_c.copy_from_slice(&theta[k..k + nl]);
        }
        Ok(())
    }

    /// dℓ/dΘ from dℓ/d(A, B, C, d, D, E, F, c), through F = G Gᵀ + s·I + H − Hᵀ:
    /// dℓ/dG = (dℓ/dF + dℓ/dFᵀ) G, dℓ/dH = dℓ/dF − dℓ/dFᵀ.
    pub fn pullback(&self, grad: &LcsGrad) -> Vec<f64> {
        let gf = &grad.f;
        let mut as_params = LcsParams {
            a: grad.a.clone(),
            b: grad.b.clone(),
            c: grad.c.clone(),
            d: grad.d.clone(),
            dd: grad.dd.clone(),
            e: grad.e.clone(),
            g: (gf + gf.transpose()) * &self.g,
            h: gf - gf.transpose(),
            lcp_c: grad.lcp_c.clone(),
            s: self.s,
            learn_c: self.learn_c,
        };
        if !self.learn_c {
            as_params.lcp_c.fill(0.0);
        }
        as_params.theta()
    }

    /// Writes the model as a small, readable JSON file, atomically (temporary file + rename).
    pub fn save(&self, path: &Path) -> Result<(), LcsError> {
        let text = serde_json::to_string_pretty(&ModelFile::from(self)).expect("serialisable");
        crate::io::write_atomic(path, text.as_bytes())
            .map_err(|e| LcsError::Io(format!("writing {}: {e}", path.display())))
    }

    /// Reads a model written by [`LcsParams::save`], checking dimensions and values.
    pub fn load(path: &Path) -> Result<Self, LcsError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LcsError::Io(format!("reading {}: {e}", path.display())))?;
        Self::from_json(&text).map_err(|e| match e {
            LcsError::ModelFile(m) => LcsError::ModelFile(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Parses the JSON model format.
    pub fn from_json(text: &str) -> Result<Self, LcsError> {
        let f: ModelFile =
            serde_json::from_str(text).map_err(|e| LcsError::ModelFile(e.to_string()))?;
        f.into_params()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(&ModelFile::from(self)).expect("serialisable")
    }
}

/// On-disk form of [`LcsParams`]: dimensions, then each block as rows.
#[derive(Serialize, Deserialize)]
struct ModelFile {
    format: String,
    nx: usize,
    nu: usize,
    nl: usize,
    s: f64,
    learn_c: bool,
    #[serde(rename = "A")]
    a: Vec<Vec<f64>>,
    #[serde(rename = "B")]
    b: Vec<Vec<f64>>,
    #[serde(rename = "C")]
    c: Vec<Vec<f64>>,
    d: Vec<f64>,
    #[serde(rename = "D")]
    dd: Vec<Vec<f64>>,
    #[serde(rename = "E")]
    e: Vec<Vec<f64>>,
    #[serde(rename = "G")]
    g: Vec<Vec<f64>>,
    #[serde(rename = "H")]
    h: Vec<Vec<f64>>,
    #[serde(rename = "c")]
    lcp_c: Vec<f64>,
}

const FORMAT: &str = "lcsrl-lcs-v1";

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

fn from_rows(name: &str, r: &[Vec<f64>], nr: usize, nc: usize) -> Result<DMatrix<f64>, LcsError> {
    if r.len() != nr || r.iter().any(|row| row.len() != nc) {
        return Err(LcsError::ModelFile(format!(
            "{name} must be {nr}x{nc}, found {} rows of lengths {:?}",
            r.len(),
            r.iter().map(|x| x.len()).collect::<Vec<_>>()
        )));
    }
    let m = DMatrix::from_fn(nr, nc, |i, j| r[i][j]);
    if let Some(i) = m.iter().position(|v| !v.is_finite()) {
        return Err(LcsError::NonFinite(format!(
            "{name}[{},{}] = {}",
            i % nr,
            i / nr,
            m[i]
        )));
    }
    Ok(m)
}

fn from_vec(name: &str, v: &[f64], n: usize) -> Result<DVector<f64>, LcsError> {
    if v.len() != n {
        return Err(LcsError::ModelFile(format!(
            "{name} must have length {n}, found {}",
            v.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(LcsError::NonFinite(format!("{name}[{i}] = {}", v[i])));
    }
    Ok(DVector::from_column_slice(v))
}

impl From<&LcsParams> for ModelFile {
    fn from(p: &LcsParams) -> Self {
        let LcsDims { nx, nu, nl } = p.dims();
        ModelFile {
            format: FORMAT.into(),
            nx,
            nu,
            nl,
            s: p.s,
            learn_c: p.learn_c,
            a: rows(&p.a),
            b: rows(&p.b),
            c: rows(&p.c),
            d: p.d.as_slice().to_vec(),
            dd: rows(&p.dd),
            e: rows(&p.e),
            g: rows(&p.g),
            h: rows(&p.h),
            lcp_c: p.lcp_c.as_slice().to_vec(),
        }
    }
}

impl ModelFile {
    fn into_params(self) -> Result<LcsParams, LcsError> {
        if self.format != FORMAT {
            return Err(LcsError::ModelFile(format!(
                "unknown format {:?}, expected {FORMAT:?}",
                self.format
            )));
        }
        let (nx, nu, nl) = (self.nx, self.nu, self.nl);
        if nx == 0 || nu == 0 || nl == 0 {
            return Err(LcsError::ModelFile(format!(
                "dimensions must be positive: nx={nx}, nu={nu}, nl={nl}"
            )));
        }
        if !(self.s.is_finite() && self.s > 0.0) {
            return Err(LcsError::ModelFile(format!(
                "s must be positive and finite, found {}",
                self.s
            )));
        }
        let p = LcsParams {
            a: from_rows("A", &self.a, nx, nx)?,
            b: from_rows("B", &self.b, nx, nu)?,
            c: from_rows("C", &self.c, nx, nl)?,
            d: from_vec("d", &self.d, nx)?,
            dd: from_rows("D", &self.dd, nl, nx)?,
            e: from_rows("E", &self.e, nl, nu)?,
            g: from_rows("G", &self.g, nl, nl)?,
            h: from_rows("H", &self.h, nl, nl)?,
            lcp_c: from_vec("c", &self.lcp_c, nl)?,
            s: self.s,
            learn_c: self.learn_c,
        };
        // Finite entries can still overflow F = G Gᵀ + s·I + H − Hᵀ (G ~ 1e200).
        p.to_lcs()
            .validate()
            .map_err(|e| LcsError::ModelFile(format!("the model's LCS is not usable ({e})")))?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dims() -> LcsDims {
        LcsDims {
            nx: 9,
            nu: 6,
            nl: 5,
        }
    }

    #[test]
    fn baseline_parameter_count_is_314() {
        let p = LcsParams::zeros(dims(), 0.1, false);
        assert_eq!(p.n_params(), 314);
        assert_eq!(LcsParams::zeros(dims(), 0.1, true).n_params(), 319);
    }

    #[test]
    fn block_lens_tile_theta() {
        for learn_c in [false, true] {
            let p = LcsParams::random(dims(), 0.1, learn_c, 1.0, 4);
            let lens = p.block_lens();
            assert_eq!(lens.iter().map(|(_, n)| n).sum::<usize>(), p.n_params());
            // B starts right after A (9×9) and is row-major: Θ[81 + 1] = B[0, 1].
            assert_eq!(lens[0], ("A", 81));
            assert_eq!(p.theta()[lens[0].1 + 1], p.b[(0, 1)]);
            assert_eq!(lens.last().unwrap().0, if learn_c { "c" } else { "H" });
        }
    }

    #[test]
    fn theta_round_trips_and_is_row_major() {
        let p = LcsParams::random(dims(), 0.1, true, 1.0, 3);
        let th = p.theta();
        let mut q = LcsParams::zeros(dims(), 0.1, true);
        q.set_theta(&th).unwrap();
        assert_eq!(p, q);
        assert_eq!(th[1], p.a[(0, 1)]);
    }

    #[test]
    fn f_is_p_matrix_sym_part_pd() {
        let p = LcsParams::random(dims(), 0.1, false, 1.0, 5);
        let f = p.f();
        let sym = &f + f.transpose();
        let ev = sym.symmetric_eigen().eigenvalues;
        assert!(ev.min() >= 0.2 - 1e-12, "{ev}");
    }

    #[test]
    fn pullback_matches_finite_differences() {
        // ℓ(Θ) = Σ W ∘ F(Θ) + Σ V ∘ A, a linear functional of the assembled model.
        let p = LcsParams::random(
            LcsDims {
                nx: 3,
                nu: 2,
                nl: 3,
            },
            0.1,
            true,
            1.0,
            9,
        );
        let lcs = p.to_lcs();
        let mut g = LcsGrad::zeros(p.dims());
        let w = DMatrix::from_fn(3, 3, |i, j| (i as f64 + 1.0) * 0.3 - j as f64 * 0.7);
        g.f = w.clone();
        g.a = DMatrix::from_fn(3, 3, |i, j| (i * 3 + j) as f64 * 0.1);
        g.lcp_c = DVector::from_vec(vec![0.5, -1.0, 2.0]);
        let ell = |q: &LcsParams| {
            let l = q.to_lcs();
            l.f.component_mul(&w).sum() + l.a.component_mul(&g.a).sum() + l.lcp_c.dot(&g.lcp_c)
        };
        let _ = lcs;
        let grad = p.pullback(&g);
        let th = p.theta();
        for k in 0..th.len() {
            let h = 1e-6;
            let mut tp = th.clone();
            tp[k] += h;
            let mut tm = th.clone();
            tm[k] -= h;
            let mut qp = p.clone();
            qp.set_theta(&tp).unwrap();
            let mut qm = p.clone();
            qm.set_theta(&tm).unwrap();
            let fd = (ell(&qp) - ell(&qm)) / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "k={k} fd={fd} an={}",
                grad[k]
            );
        }
    }

    #[test]
    fn json_round_trip_and_errors() {
        let p = LcsParams::random(dims(), 0.1, false, 0.001, 1);
        let q = LcsParams::from_json(&p.to_json()).unwrap();
        assert_eq!(p, q);
        let bad = p.to_json().replace("\"nx\": 9", "\"nx\": 8");
        let err = LcsParams::from_json(&bad).unwrap_err().to_string();
        assert!(err.contains("A must be 8x8"), "{err}");
        let err = LcsParams::from_json("{not json").unwrap_err().to_string();
        assert!(err.contains("model file"), "{err}");
    }
}
