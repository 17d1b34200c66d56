//! Exact solution of the linear complementarity problem (LCP)
//!
//! ```text
//! find z:  w = M z + q,   0 <= z  ⟂  w >= 0
//! ```
//!
//! by Lemke's complementary pivoting method with the covering vector e = 1 and a
//! lexicographic ratio test (which makes every pivot well defined under degeneracy, so the
//! method cannot cycle). After the last pivot the solution is polished: the linear system of
//! the final complementary basis, M_αα z_α = −q_α, is solved directly by LU, which removes the
//! rounding the pivots accumulated. For a P-matrix M (every principal minor positive; the LCS
//! parameterisation F = G Gᵀ + s·I + H − Hᵀ is one) the solution exists, is unique, and Lemke's
//! method finds it.
//!
//! [`Lcs::predict`] uses it for one step of the LCS (paper eq. 1).

use nalgebra::{DMatrix, DVector};

use crate::{Lcs, LcsError};

/// Options of [`lemke`].
#[derive(Clone, Copy, Debug)]
pub struct LemkeOptions {
    /// Maximum number of pivots; `None` picks `1000 + 50·n²`.
    pub max_pivots: Option<usize>,
    /// Pivot tolerance: entering-column entries at most this (relative to the column's
    /// largest magnitude) do not block.
    pub pivot_tol: f64,
}

impl Default for LemkeOptions {
    fn default() -> Self {
        Self {
            max_pivots: None,
            pivot_tol: 1e-12,
        }
    }
}

/// A solution of an LCP and how it was found.
#[derive(Clone, Debug, PartialEq)]
pub struct LcpSolution {
    pub z: DVector<f64>,
    /// w = M z + q.
    pub w: DVector<f64>,
    /// Number of Lemke pivots (0 when q >= 0).
    pub pivots: usize,
    /// max(‖min(z, 0)‖∞, ‖min(w, 0)‖∞, max_i |z_i w_i|) of the returned solution.
    pub residual: f64,
    /// Found by [`solve_lcp`]'s fallback, the enumeration of the complementary bases, after
    /// Lemke's method failed (an ill-conditioned M: its pivots lost the basis to rounding).
    pub enumerated: bool,
}

/// Complementarity residual of (z, w): the worst violation of z >= 0, w >= 0, z_i w_i = 0.
pub fn lcp_residual(z: &DVector<f64>, w: &DVector<f64>) -> f64 {
    let mut r: f64 = 0.0;
    for (zi, wi) in z.iter().zip(w.iter()) {
        r = r.max(-zi).max(-wi).max((zi * wi).abs());
    }
    r
}

/// Largest n for which [`solve_lcp`] falls back to enumerating the 2ⁿ complementary bases.
pub const ENUMERATION_MAX_N: usize = 12;

/// Solves LCP(M, q) by Lemke's method with default options; if that fails (ray termination
/// or a residual above tolerance, which on ill-conditioned P-matrices is rounding in the
/// pivots, not a missing solution) and n ≤ [`ENUMERATION_MAX_N`], by enumerating the
/// complementary bases α (M_αα z_α = −q_α by LU with a step of iterative refinement) and
/// keeping the one of least residual — a P-matrix LCP's unique solution is one of them. The
/// returned solution says which method found it ([`LcpSolution::enumerated`]).
pub fn solve_lcp(m: &DMatrix<f64>, q: &DVector<f64>) -> Result<LcpSolution, LcsError> {
    match lemke(m, q, &LemkeOptions::default()) {
        Err(LcsError::Lcp(why)) if q.len() <= ENUMERATION_MAX_N => {
            enumerate(m, q).ok_or_else(|| {
                LcsError::Lcp(format!(
                    "{why}; enumerating the {} complementary bases found no solution within \
                     tolerance either",
                    1usize << q.len()
                ))
            })
        }
        other => other,
    }
}

/// The complementary basis solution of least residual, if it is within tolerance.
fn enumerate(m: &DMatrix<f64>, q: &DVector<f64>) -> Option<LcpSolution> {
    let n = q.len();
    let mut best: Option<(f64, DVector<f64>, DVector<f64>)> = None;
    for mask in 0u32..(1 << n) {
        let alpha: Vec<usize> = (0..n).filter(|i| mask >> i & 1 == 1).collect();
        let Some(mut z) = polish(m, q, &alpha) else {
            continue;
        };
        // One step of iterative refinement on the basis' system.
        if !alpha.is_empty() {
            let r = m * &z + q;
            let k = alpha.len();
            let maa = DMatrix::from_fn(k, k, |i, j| m[(alpha[i], alpha[j])]);
            let ra = DVector::from_fn(k, |i, _| -r[alpha[i]]);
            if let Some(dz) = maa.lu().solve(&ra) {
                for (i, &a) in alpha.iter().enumerate() {
                    if dz[i].is_finite() {
                        z[a] = (z[a] + dz[i]).max(0.0);
                    }
                }
            }
        }
        let w = m * &z + q;
        let res = lcp_residual(&z, &w);
        if best.as_ref().is_none_or(|b| res < b.0) {
            best = Some((res, z, w));
        }
    }
    let (residual, z, w) = best?;
    let scale = 1.0 + q.amax() + z.amax() * m.amax();
    (residual <= 1e-8 * scale).then_some(LcpSolution {
        z,
        w,
        pivots: 0,
        residual,
        enumerated: true,
    })
}

/// Solves LCP(M, q) by Lemke's method (covering vector e = 1, lexicographic ratio test).
///
/// Errors: [`LcsError::Dimension`] / [`LcsError::NonFinite`] for bad input, [`LcsError::Lcp`]
/// on ray termination (the LCP may have no solution: M is not a P-matrix) or when the pivot
/// limit is reached.
pub fn lemke(
    m: &DMatrix<f64>,
    q: &DVector<f64>,
    opts: &LemkeOptions,
) -> Result<LcpSolution, LcsError> {
    check_lcp_input(m, q)?;
    if q.iter().all(|&v| v >= 0.0) {
        return Ok(trivial_solution(q));
    }
    let n = q.len();
    let max_pivots = opts.max_pivots.unwrap_or(1000 + 50 * n * n);
    let mut tab = Tableau::new(m, q);
    let pivots = tab.pivot_until_z0_leaves(opts.pivot_tol, max_pivots)?;
    polished_solution(m, q, &tab, pivots)
}

/// Checks that M is n × n for q of length n and that both are finite.
fn check_lcp_input(m: &DMatrix<f64>, q: &DVector<f64>) -> Result<(), LcsError> {
    let n = q.len();
    if m.shape() != (n, n) {
        return Err(LcsError::Dimension(format!(
            "LCP matrix M is {}x{}, q has length {n}",
            m.nrows(),
            m.ncols()
        )));
    }
    if let Some(i) = m.iter().position(|v| !v.is_finite()) {
        return Err(LcsError::NonFinite(format!(
            "LCP matrix M[{},{}] = {}",
            i % n,
            i / n,
            m[i]
        )));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(LcsError::NonFinite(format!("LCP vector q[{i}] = {}", q[i])));
    }
    Ok(())
}

/// The solution z = 0, w = q of an LCP with q >= 0 (no pivots).
fn trivial_solution(q: &DVector<f64>) -> LcpSolution {
    let z = DVector::zeros(q.len());
    LcpSolution {
        w: q.clone(),
        residual: lcp_residual(&z, q),
        z,
        pivots: 0,
        enumerated: false,
    }
}

/// Lemke's tableau B⁻¹ [I | −M | −e | q] (row-major, n × (2n + 2)) and its basis: columns
/// 0..n are w, n..2n are z, 2n is z0, 2n+1 the rhs. Columns 0..n hold B⁻¹ itself, which the
/// lexicographic ratio test reads.
struct Tableau {
    n: usize,
    /// Number of columns, 2n + 2.
    nc: usize,
    t: Vec<f64>,
    /// The basic variable (a column index) of each row.
    basis: Vec<usize>,
}

impl Tableau {
    /// The initial tableau [I | −M | −e | q] with the basis w.
    fn new(m: &DMatrix<f64>, q: &DVector<f64>) -> Self {
        let n = q.len();
        let nc = 2 * n + 2;
        let (z0, rhs) = (2 * n, 2 * n + 1);
        let mut t = vec![0.0; n * nc];
        for i in 0..n {
            let row = &mut t[i * nc..(i + 1) * nc];
            row[i] = 1.0;
            for j in 0..n {
                row[n + j] = -m[(i, j)];
            }
            row[z0] = -1.0;
            row[rhs] = q[i];
        }
        Self {
            n,
            nc,
            t,
            basis: (0..n).collect(),
        }
    }

    /// Column of the artificial variable z0.
    fn z0(&self) -> usize {
        2 * self.n
    }

    /// Column of the right-hand side.
    fn rhs(&self) -> usize {
        2 * self.n + 1
    }

    /// Entry (i, j) of the tableau.
    fn at(&self, i: usize, j: usize) -> f64 {
        self.t[i * self.nc + j]
    }

    /// Component k of the lexicographic key of row i divided by `div`: (rhs_i, B⁻¹_i·) / div.
    fn key(&self, i: usize, k: usize, div: f64) -> f64 {
        let v = if k == 0 {
            self.at(i, self.rhs())
        } else {
            self.at(i, k - 1)
        };
        v / div
    }

    /// Whether row a's key divided by da is lexicographically smaller than row b's divided
    /// by db (components within a relative 1e-13 count as equal).
    fn lex_less(&self, a: usize, da: f64, b: usize, db: f64) -> bool {
        for k in 0..=self.n {
            let (x, y) = (self.key(a, k, da), self.key(b, k, db));
            let tol = 1e-13 * (1.0 + x.abs().max(y.abs()));
            if x < y - tol {
                return true;
            }
            if x > y + tol {
                return false;
            }
        }
        false
    }

    /// Row leaving when z0 first enters: the lexicographically smallest (q_i, e_iᵀ).
    fn initial_leaving_row(&self) -> usize {
        let mut r = 0;
        for i in 1..self.n {
            if self.lex_less(i, 1.0, r, 1.0) {
                r = i;
            }
        }
        r
    }

    /// Pivots on (r, enter), makes `enter` basic in row r and returns the variable that left.
    fn pivot_in(&mut self, r: usize, enter: usize) -> usize {
        pivot(&mut self.t, self.nc, self.n, r, enter);
        std::mem::replace(&mut self.basis[r], enter)
    }

    /// The complement of variable v (w_i ↔ z_i): the next entering variable when v left.
    fn complement(&self, v: usize) -> usize {
        if v < self.n {
            v + self.n
        } else {
            v - self.n
        }
    }

    /// Lexicographic ratio test on column `enter`: the blocking row, preferring z0 on a tie
    /// of the ratio (it ends the method); `None` on a secondary ray.
    fn ratio_test(&self, enter: usize, pivot_tol: f64) -> Option<usize> {
        let (n, rhs, z0) = (self.n, self.rhs(), self.z0());
        let colmax = (0..n).map(|i| self.at(i, enter).abs()).fold(0.0, f64::max);
        let tol = pivot_tol * colmax.max(1e-300);
        let mut best: Option<usize> = None;
        for i in 0..n {
            let ci = self.at(i, enter);
            if ci <= tol {
                continue;
            }
            best = match best {
                None => Some(i),
                Some(b) => {
                    let cb = self.at(b, enter);
                    let (ri, rb) = (self.at(i, rhs) / ci, self.at(b, rhs) / cb);
                    let tie = (ri - rb).abs() <= 1e-13 * (1.0 + ri.abs().max(rb.abs()));
                    if tie && self.basis[i] == z0 {
                        Some(i)
                    } else if tie && self.basis[b] == z0 {
                        Some(b)
                    } else if self.lex_less(i, ci, b, cb) {
                        Some(i)
                    } else {
                        Some(b)
                    }
                }
            };
        }
        best
    }

    /// Complementary pivoting from z0 entering until z0 leaves the basis; returns the number
    /// of pivots. Errors on the pivot limit and on a secondary ray.
    fn pivot_until_z0_leaves(
        &mut self,
        pivot_tol: f64,
        max_pivots: usize,
    ) -> Result<usize, LcsError> {
        let (n, z0) = (self.n, self.z0());
        let mut r = self.initial_leaving_row();
        let mut enter = z0;
        let mut pivots = 0;
        loop {
            let leaving = self.pivot_in(r, enter);
            pivots += 1;
            if leaving == z0 {
                return Ok(pivots);
            }
            if pivots >= max_pivots {
                return Err(LcsError::Lcp(format!(
                    "Lemke's method reached its pivot limit ({max_pivots}) with n = {n}"
                )));
            }
            enter = self.complement(leaving);
            r = self.ratio_test(enter, pivot_tol).ok_or_else(|| {
                LcsError::Lcp(format!(
                    "Lemke's method ended on a secondary ray after {pivots} pivots \
                     (n = {n}): the LCP may have no solution (is M a P-matrix?)"
                ))
            })?;
        }
    }

    /// z of the current basis (basic z_i = rhs of its row, clipped at 0; the rest 0).
    fn basic_z(&self) -> DVector<f64> {
        let n = self.n;
        let mut z = DVector::zeros(n);
        for (i, &bv) in self.basis.iter().enumerate() {
            if (n..2 * n).contains(&bv) {
                z[bv - n] = self.at(i, self.rhs()).max(0.0);
            }
        }
        z
    }

    /// The complementary index set α: the indices i with z_i basic.
    fn basic_z_indices(&self) -> Vec<usize> {
        let n = self.n;
        self.basis
            .iter()
            .filter(|&&bv| (n..2 * n).contains(&bv))
            .map(|&bv| bv - n)
            .collect()
    }
}

/// The final basis' solution, replaced by its polish (M_αα z_α = −q_α by LU) unless that
/// has a larger residual; errors when the residual is above tolerance.
fn polished_solution(
    m: &DMatrix<f64>,
    q: &DVector<f64>,
    tab: &Tableau,
    pivots: usize,
) -> Result<LcpSolution, LcsError> {
    let n = q.len();
    let z = tab.basic_z();
    let alpha = tab.basic_z_indices();
    let w = m * &z + q;
    let mut best = (lcp_residual(&z, &w), z, w);
    if let Some(zp) = polish(m, q, &alpha) {
        let wp = m * &zp + q;
        let rp = lcp_residual(&zp, &wp);
        if rp <= best.0 {
            best = (rp, zp, wp);
        }
    }
    let (residual, z, w) = best;
    let scale = 1.0 + q.amax() + z.amax() * m.amax();
    if residual > 1e-8 * scale {
        return Err(LcsError::Lcp(format!(
            "Lemke's method ended with complementarity residual {residual:e} (n = {n}); \
             the problem is too ill-conditioned"
        )));
    }
    Ok(LcpSolution {
        z,
        w,
        pivots,
        residual,
        enumerated: false,
    })
}

/// Gauss–Jordan pivot of the tableau on (r, col).
fn pivot(t: &mut [f64], nc: usize, n: usize, r: usize, col: usize) {
    let p = t[r * nc + col];
    for j in 0..nc {
        t[r * nc + j] /= p;
    }
    t[r * nc + col] = 1.0;
    for i in 0..n {
        if i == r {
            continue;
        }
        let f = t[i * nc + col];
        if f == 0.0 {
            continue;
        }
        for j in 0..nc {
            t[i * nc + j] -= f * t[r * nc + j];
        }
        t[i * nc + col] = 0.0;
    }
}

/// z with z_α = −M_αα⁻¹ q_α and zero elsewhere, clipped at 0; `None` if M_αα is singular.
fn polish(m: &DMatrix<f64>, q: &DVector<f64>, alpha: &[usize]) -> Option<DVector<f64>> {
    let n = q.len();
    let mut z = DVector::zeros(n);
    if alpha.is_empty() {
        return Some(z);
    }
    let k = alpha.len();
    let maa = DMatrix::from_fn(k, k, |i, j| m[(alpha[i], alpha[j])]);
    let qa = DVector::from_fn(k, |i, _| -q[alpha[i]]);
    let za = maa.lu().solve(&qa)?;
    for (i, &a) in alpha.iter().enumerate() {
        if !za[i].is_finite() {
            return None;
        }
        z[a] = za[i].max(0.0);
    }
    Some(z)
}

impl Lcs {
    /// One step of the LCS (paper eq. 1): λ solves the LCP 0 <= λ ⟂ D x + E u + F λ + c >= 0
    /// exactly (Lemke), and x' = A x + B u + C λ + d. Returns (x', λ).
    pub fn predict(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
    ) -> Result<(DVector<f64>, DVector<f64>), LcsError> {
        let dims = self.dims();
        if x.len() != dims.nx || u.len() != dims.nu {
            return Err(LcsError::Dimension(format!(
                "predict: x has length {}, u has length {}; the LCS has nx = {}, nu = {}",
                x.len(),
                u.len(),
                dims.nx,
                dims.nu
            )));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(LcsError::NonFinite(format!("predict: x[{i}] = {}", x[i])));
        }
        if let Some(i) = u.iter().position(|v| !v.is_finite()) {
            return Err(LcsError::NonFinite(format!("predict: u[{i}] = {}", u[i])));
        }
        let sol = solve_lcp(&self.f, &self.lcp_offset(x, u))?;
        let x_next = self.step_with(x, u, &sol.z);
        Ok((x_next, sol.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every principal minor of m is positive.
    fn is_p_matrix(m: &DMatrix<f64>) -> bool {
        let n = m.nrows();
        (1u32..(1 << n)).all(|mask| {
            let idx: Vec<usize> = (0..n).filter(|i| mask >> i & 1 == 1).collect();
            let sub = DMatrix::from_fn(idx.len(), idx.len(), |i, j| m[(idx[i], idx[j])]);
            sub.determinant() > 1e-9
        })
    }

    /// All solutions of LCP(M, q) by enumerating the complementary index sets α.
    fn brute_force(m: &DMatrix<f64>, q: &DVector<f64>) -> Vec<DVector<f64>> {
        let n = q.len();
        let mut out = vec![];
        for mask in 0u32..(1 << n) {
            let alpha: Vec<usize> = (0..n).filter(|i| mask >> i & 1 == 1).collect();
            let mut z = DVector::zeros(n);
            if !alpha.is_empty() {
                let k = alpha.len();
                let maa = DMatrix::from_fn(k, k, |i, j| m[(alpha[i], alpha[j])]);
                let qa = DVector::from_fn(k, |i, _| -q[alpha[i]]);
                let Some(za) = maa.lu().solve(&qa) else {
                    continue;
                };
                for (i, &a) in alpha.iter().enumerate() {
                    z[a] = za[i];
                }
            }
            let w = m * &z + q;
            let tol = 1e-10 * (1.0 + q.amax());
            if z.iter().all(|&v| v >= -tol) && w.iter().all(|&v| v >= -tol) {
                out.push(z);
            }
        }
        out
    }

    fn random_p_matrix(n: usize, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
        loop {
            let kind = rng.random_range(0..3);
            let m = match kind {
                // G Gᵀ + s I + H − Hᵀ: the LCS parameterisation.
                0 => {
                    let g = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
                    let h = DMatrix::from_fn(n, n, |_, _| rng.random_range(-2.0..2.0));
                    &g * g.transpose() + DMatrix::identity(n, n) * 0.1 + &h - h.transpose()
                }
                // Triangular with positive diagonal and large off-diagonal entries, slightly
                // perturbed: a P-matrix whose symmetric part is indefinite.
                1 => DMatrix::from_fn(n, n, |i, j| {
                    if i == j {
                        rng.random_range(0.5..2.0)
                    } else if i < j {
                        rng.random_range(-3.0..3.0)
                    } else {
                        rng.random_range(-0.05..0.05)
                    }
                }),
                // Diagonally dominant with random signs.
                _ => DMatrix::from_fn(n, n, |i, j| {
                    if i == j {
                        n as f64 + rng.random_range(0.0..1.0)
                    } else {
                        rng.random_range(-1.0..1.0)
                    }
                }),
            };
            if is_p_matrix(&m) {
                return m;
            }
        }
    }

    #[test]
    fn lemke_matches_brute_force_on_random_p_matrix_lcps() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut max_res: f64 = 0.0;
        let mut nontrivial = 0;
        for n in 1..=8 {
            for trial in 0..60 {
                let m = random_p_matrix(n, &mut rng);
                let mut q = DVector::from_fn(n, |_, _| rng.random_range(-2.0..2.0));
                // Degenerate right-hand sides: zeros and repeated values.
                if trial % 5 == 1 {
                    q[rng.random_range(0..n)] = 0.0;
                }
                if trial % 5 == 2 && n > 1 {
                    q[1] = q[0];
                }
                if trial % 7 == 3 {
                    q.fill(-1.0);
                }
                let sol = solve_lcp(&m, &q).unwrap();
                let all = brute_force(&m, &q);
                assert!(!all.is_empty());
                // A P-matrix LCP has a unique solution.
                for zb in &all {
                    assert!(
                        (zb - &all[0]).amax() <= 1e-8 * (1.0 + all[0].amax()),
                        "two solutions"
                    );
                }
                let zb = &all[0];
                assert!(
                    (&sol.z - zb).amax() <= 1e-9 * (1.0 + zb.amax()),
                    "n={n} trial={trial}: lemke {} brute {}",
                    sol.z,
                    zb
                );
                assert!(sol.residual <= 1e-9, "residual {}", sol.residual);
                assert_eq!(sol.residual, lcp_residual(&sol.z, &(&m * &sol.z + &q)));
                max_res = max_res.max(sol.residual);
                if sol.pivots > 0 {
                    nontrivial += 1;
                }
            }
        }
        assert!(nontrivial > 300, "{nontrivial}");
        assert!(max_res <= 1e-9);
    }

    /// Ill-conditioned P-matrices of the LCS's form, G Gᵀ + s I + (H − Hᵀ), G's singular
    /// values spread over 10^(−e/2)..1 and s = 10^(−e), q of magnitudes 1e-3..1e3: every LCP
    /// is solved within tolerance up to cond ≈ 1e10 (Lemke, or its enumeration fallback where
    /// rounding lost Lemke's basis; the fallback is exercised). Beyond, z ~ q/s is so large
    /// that z∘w cannot be computed to tolerance in f64, and the error says so.
    #[test]
    fn ill_conditioned_p_matrix_lcps_are_solved() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut enumerated = 0;
        for e in [4, 6, 8, 10] {
            for _ in 0..200 {
                let n = rng.random_range(2..=8);
                let orth = |rng: &mut ChaCha8Rng| {
                    DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0))
                        .qr()
                        .q()
                };
                let (u, v) = (orth(&mut rng), orth(&mut rng));
                let sv = DVector::from_fn(n, |i, _| {
                    10f64.powf(-(e as f64) / 2.0 * i as f64 / (n - 1) as f64)
                });
                let g = &u * DMatrix::from_diagonal(&sv) * v.transpose();
                let h = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1e-3..1e-3));
                let m = &g * g.transpose() + DMatrix::identity(n, n) * 10f64.powi(-e) + &h
                    - h.transpose();
                let scale = 10f64.powf(rng.random_range(-3.0..3.0));
                let q = DVector::from_fn(n, |_, _| scale * rng.random_range(-1.0..1.0));
                let sol =
                    solve_lcp(&m, &q).unwrap_or_else(|err| panic!("cond 1e{e}, n = {n}: {err}"));
                let w = &m * &sol.z + &q;
                let tol = 1e-8 * (1.0 + q.amax() + sol.z.amax() * m.amax());
                assert!(lcp_residual(&sol.z, &w) <= tol, "cond 1e{e}: residual");
                enumerated += sol.enumerated as usize;
            }
        }
        assert!(enumerated >= 1, "the enumeration fallback was never needed");
    }

    #[test]
    fn lemke_solves_larger_p_matrix_lcps_accurately() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for n in [12, 16, 20, 30] {
            for _ in 0..10 {
                let g = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
                let h = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
                let m = &g * g.transpose() + DMatrix::identity(n, n) * 0.1 + &h - h.transpose();
                let q = DVector::from_fn(n, |_, _| rng.random_range(-2.0..2.0));
                let sol = solve_lcp(&m, &q).unwrap();
                assert!(sol.residual <= 1e-9, "n={n}: residual {}", sol.residual);
            }
        }
    }

    #[test]
    fn lemke_solves_a_copositive_friction_lcp() {
        // 1-D Coulomb friction (λ+, λ−, slack γ), not a P-matrix: the sliding velocity
        // v' = v + λ+ − λ− with |λ+ − λ−| <= μ.
        let m = DMatrix::from_row_slice(3, 3, &[1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 0.0]);
        for (v, mu, v_next) in [(2.0, 0.5, 1.5), (-2.0, 0.5, -1.5), (0.3, 0.5, 0.0)] {
            let q = DVector::from_vec(vec![v, -v, mu]);
            let sol = solve_lcp(&m, &q).unwrap();
            assert!(sol.residual <= 1e-12);
            let vn = v + sol.z[0] - sol.z[1];
            assert!((vn - v_next).abs() < 1e-12, "v={v}: v' = {vn}");
        }
    }

    #[test]
    fn lemke_handles_fully_degenerate_q() {
        // q = 0 except one negative entry and M with ties everywhere.
        let m = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 3.0]);
        let q = DVector::from_vec(vec![-1.0, 0.0, 0.0]);
        let sol = solve_lcp(&m, &q).unwrap();
        assert!((sol.z[0] - 1.0).abs() < 1e-12, "{}", sol.z);
        assert!(sol.residual < 1e-12);
    }

    #[test]
    fn ray_termination_is_an_error() {
        // M = −I, q = −1: w = −z − 1 < 0 for every z >= 0, no solution.
        let m = -DMatrix::<f64>::identity(2, 2);
        let q = DVector::from_vec(vec![-1.0, -1.0]);
        let err = solve_lcp(&m, &q).unwrap_err().to_string();
        assert!(err.contains("secondary ray"), "{err}");
    }

    #[test]
    fn pivot_limit_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let m = random_p_matrix(6, &mut rng);
        let q = DVector::from_element(6, -1.0);
        let opts = LemkeOptions {
            max_pivots: Some(1),
            ..Default::default()
        };
        let err = lemke(&m, &q, &opts).unwrap_err().to_string();
        assert!(err.contains("pivot limit"), "{err}");
    }

    #[test]
    fn bad_input_is_an_error() {
        let m = DMatrix::<f64>::identity(2, 2);
        let err = solve_lcp(&m, &DVector::from_vec(vec![1.0, f64::NAN]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("q[1]"), "{err}");
        let err = solve_lcp(&m, &DVector::from_vec(vec![1.0]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("dimension"), "{err}");
    }

    #[test]
    fn predict_steps_the_lcs() {
        use crate::{LcsDims, LcsParams};
        let dims = LcsDims {
            nx: 4,
            nu: 2,
            nl: 3,
        };
        let lcs = LcsParams::random(dims, 0.1, true, 1.0, 4).to_lcs();
        let x = DVector::from_vec(vec![0.3, -0.2, 0.5, 1.0]);
        let u = DVector::from_vec(vec![-1.0, 0.4]);
        let (xn, lam) = lcs.predict(&x, &u).unwrap();
        let w = &lcs.f * &lam + lcs.lcp_offset(&x, &u);
        assert!(lcp_residual(&lam, &w) <= 1e-12);
        assert_eq!(xn, lcs.step_with(&x, &u, &lam));
        let err = lcs.predict(&DVector::zeros(3), &u).unwrap_err().to_string();
        assert!(err.contains("nx = 4"), "{err}");
        let mut xb = x.clone();
        xb[2] = f64::INFINITY;
        let err = lcs.predict(&xb, &u).unwrap_err().to_string();
        assert!(err.contains("x[2]"), "{err}");
    }
}
