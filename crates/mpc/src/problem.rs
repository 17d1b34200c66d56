//! The LCS-MPC problem (paper eq. 3), its quadratic cost (eq. 13) and its primal-dual solution.

use lcs::Lcs;
use nalgebra::{DMatrix, DVector};

use crate::MpcError;

/// Quadratic stage and final cost: (x − x_ref)ᵀQ(x − x_ref) + uᵀRu per stage,
/// (x_H − x_ref)ᵀQ_f(x_H − x_ref) at the end.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadCost {
    pub q: DMatrix<f64>,
    pub r: DMatrix<f64>,
    pub q_f: DMatrix<f64>,
    pub x_ref: DVector<f64>,
}

impl QuadCost {
    /// (x − x_ref)ᵀ W (x − x_ref), in the scratch's buffers.
    fn state_term(&self, w: &DMatrix<f64>, x: &DVector<f64>, s: &mut ObjectiveScratch) -> f64 {
        s.e.copy_from(x);
        s.e -= &self.x_ref;
        w.mul_to(&s.e, &mut s.we);
        s.e.dot(&s.we)
    }
}

/// The buffers of [`MpcProblem::objective_with`]: x − x_ref, W(x − x_ref) and Ru, so that an
/// interior point's line search evaluates its merit without allocating.
#[derive(Clone, Debug)]
pub struct ObjectiveScratch {
    e: DVector<f64>,
    we: DVector<f64>,
    ru: DVector<f64>,
}

impl ObjectiveScratch {
    /// Buffers for a problem's sizes.
    pub fn new(p: &MpcProblem) -> Self {
        Self {
            e: DVector::zeros(p.nx()),
            we: DVector::zeros(p.nx()),
            ru: DVector::zeros(p.nu()),
        }
    }

    fn fit(&mut self, p: &MpcProblem) {
        if self.e.len() != p.nx() || self.ru.len() != p.nu() {
            *self = Self::new(p);
        }
    }
}

/// The longest horizon an [`MpcProblem`] may have (its KKT system grows with H; the
/// TriFinger MPC plans 5 steps, PDDM's MPPI 7): the one cap of every horizon — the
/// configuration's `mpc.horizon` and `pddm.horizon`, the command line's and Python's.
pub const MAX_HORIZON: usize = 200;

/// One LCS-MPC problem instance: model, cost, horizon, current state, input bounds, ε.
#[derive(Clone, Debug)]
pub struct MpcProblem {
    pub lcs: Lcs,
    pub cost: QuadCost,
    /// H: number of inputs u_0..u_{H−1}.
    pub horizon: usize,
    /// The current state x_0.
    pub x0: DVector<f64>,
    /// Input bounds, the same at every stage (±∞ allowed; lower < upper).
    pub u_lo: DVector<f64>,
    pub u_hi: DVector<f64>,
    /// The complementarity relaxation λ∘s = ε (docs/reference.md §3: 1e-5).
    pub eps: f64,
}

/// Default relaxation of λ∘s = ε (docs/reference.md §3).
pub const DEFAULT_EPS: f64 = 1e-5;

impl MpcProblem {
    /// Builds and validates a problem.
    pub fn new(
        lcs: Lcs,
        cost: QuadCost,
        horizon: usize,
        x0: DVector<f64>,
        u_lo: DVector<f64>,
        u_hi: DVector<f64>,
        eps: f64,
    ) -> Result<Self, MpcError> {
        let p = Self {
            lcs,
            cost,
            horizon,
            x0,
            u_lo,
            u_hi,
            eps,
        };
        p.validate()?;
        Ok(p)
    }

    pub fn nx(&self) -> usize {
        self.lcs.a.nrows()
    }
    pub fn nu(&self) -> usize {
        self.lcs.b.ncols()
    }
    pub fn nl(&self) -> usize {
        self.lcs.c.ncols()
    }

    /// Checks dimensions, finiteness, symmetric weights, bounds and ε.
    pub fn validate(&self) -> Result<(), MpcError> {
        self.lcs.validate()?;
        let (nx, nu, nl) = (self.nx(), self.nu(), self.nl());
        if nx == 0 || nu == 0 || nl == 0 {
            return Err(MpcError::Problem(format!(
                "dimensions must be positive: nx={nx}, nu={nu}, nλ={nl}"
            )));
        }
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return Err(MpcError::Problem(format!(
                "horizon H = {} must be in [1, {MAX_HORIZON}]",
                self.horizon
            )));
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(MpcError::Problem(format!(
                "relaxation ε must be positive and finite, found {}",
                self.eps
            )));
        }
        let c = &self.cost;
        for (name, m, n) in [("Q", &c.q, nx), ("R", &c.r, nu), ("Q_f", &c.q_f, nx)] {
            if m.shape() != (n, n) {
                return Err(MpcError::Problem(format!(
                    "cost {name} is {}x{}, expected {n}x{n}",
                    m.nrows(),
                    m.ncols()
                )));
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(MpcError::Problem(format!(
                    "cost {name}[{},{}] = {} is not finite",
                    i % n,
                    i / n,
                    m[i]
                )));
            }
            let scale = m.amax().max(1.0);
            if (m - m.transpose()).amax() > 1e-12 * scale {
                return Err(MpcError::Problem(format!("cost {name} is not symmetric")));
            }
        }
        for (name, v, n) in [("x_ref", &c.x_ref, nx), ("x0", &self.x0, nx)] {
            if v.len() != n {
                return Err(MpcError::Problem(format!(
                    "{name} has length {}, expected nx = {n}",
                    v.len()
                )));
            }
            if let Some(i) = v.iter().position(|v| !v.is_finite()) {
                return Err(MpcError::Problem(format!(
                    "{name}[{i}] = {} is not finite",
                    v[i]
                )));
            }
        }
        for (name, v) in [("u_lo", &self.u_lo), ("u_hi", &self.u_hi)] {
            if v.len() != nu {
                return Err(MpcError::Problem(format!(
                    "{name} has length {}, expected nu = {nu}",
                    v.len()
                )));
            }
            if let Some(i) = v.iter().position(|v| v.is_nan()) {
                return Err(MpcError::Problem(format!("{name}[{i}] is NaN")));
            }
        }
        for i in 0..nu {
            if self.u_lo[i] >= self.u_hi[i] {
                return Err(MpcError::Problem(format!(
                    "input bound {i}: lower {} is not below upper {}",
                    self.u_lo[i], self.u_hi[i]
                )));
            }
        }
        Ok(())
    }

    /// The objective at a trajectory (x has H+1 entries, `x[0]` = x0; u has H entries).
    pub fn objective(&self, x: &[DVector<f64>], u: &[DVector<f64>]) -> f64 {
        self.objective_with(x, u, &mut ObjectiveScratch::new(self))
    }

    /// [`MpcProblem::objective`] in a scratch's buffers (resized if they do not fit).
    pub fn objective_with(
        &self,
        x: &[DVector<f64>],
        u: &[DVector<f64>],
        s: &mut ObjectiveScratch,
    ) -> f64 {
        s.fit(self);
        let c = &self.cost;
        let h = self.horizon;
        let mut f = c.state_term(&c.q_f, &x[h], s);
        for k in 0..h {
            let state = c.state_term(&c.q, &x[k], s);
            c.r.mul_to(&u[k], &mut s.ru);
            f += state + u[k].dot(&s.ru);
        }
        f
    }
}

/// How a solve ended (only converged solves are returned; failures are [`MpcError`]s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SolveStatus {
    /// The KKT residuals met the solver's tolerance.
    Optimal,
    /// Only a looser ("acceptable") tolerance was met.
    Acceptable,
}

/// Infinity norms of the NLP's KKT conditions at a point (exact NLP: λ∘s = ε, no barrier).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KktResiduals {
    /// Equality constraints and sign violations of λ, s, u-bounds.
    pub primal: f64,
    /// Stationarity of the Lagrangian (and sign violations of the bound duals).
    pub dual: f64,
    /// z_lo∘(u − u_lo), z_hi∘(u_hi − u).
    pub complementarity: f64,
}

impl KktResiduals {
    /// The largest residual (+∞ if any is NaN).
    pub fn max(&self) -> f64 {
        if self.primal.is_nan() || self.dual.is_nan() || self.complementarity.is_nan() {
            return f64::INFINITY;
        }
        self.primal.max(self.dual).max(self.complementarity)
    }
}

/// A primal-dual point of the NLP (multiplier signs as in the crate-level Lagrangian).
/// Serialises its vectors as lists of numbers (a warm start kept in a checkpoint).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MpcSolution {
    /// u_0..u_{H−1}; `u[0]` is the MPC action.
    #[serde(with = "vectors")]
    pub u: Vec<DVector<f64>>,
    /// x_0..x_H (`x[0]` = the problem's x0).
    #[serde(with = "vectors")]
    pub x: Vec<DVector<f64>>,
    #[serde(with = "vectors")]
    pub lam: Vec<DVector<f64>>,
    #[serde(with = "vectors")]
    pub s: Vec<DVector<f64>>,
    /// Dynamics multipliers ν_k.
    #[serde(with = "vectors")]
    pub nu: Vec<DVector<f64>>,
    /// s-definition multipliers η_k.
    #[serde(with = "vectors")]
    pub eta: Vec<DVector<f64>>,
    /// Complementarity multipliers ζ_k.
    #[serde(with = "vectors")]
    pub zeta: Vec<DVector<f64>>,
    /// Input-bound multipliers (0 where the bound is infinite).
    #[serde(with = "vectors")]
    pub z_lo: Vec<DVector<f64>>,
    #[serde(with = "vectors")]
    pub z_hi: Vec<DVector<f64>>,
    pub status: SolveStatus,
    pub iterations: usize,
    /// The solver's fallback chain: how many of its starting points failed before this
    /// solution (native: 0 = the warm start or the first cold start converged; k = the k-th
    /// of its cold restarts did).
    #[serde(default)]
    pub restarts: usize,
    pub objective: f64,
    pub residuals: KktResiduals,
    /// The native solver's active set along a closed loop (`NativeOptions::active_set`),
    /// carried from a solution to the warm start made of it.
    #[serde(default)]
    pub active_set: ActiveSetRecord,
}

/// How the native solver's active-set iteration fared on the warm starts leading to a
/// solution: after it fails on `fails` warm starts in a row, the next 2^fails − 1 warm
/// starts skip it (`skip` left) and go to the interior point directly; a success resets both.
/// It lives in the solution, so a solve depends on its warm start alone, not on the solver's
/// history.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ActiveSetRecord {
    pub fails: u32,
    pub skip: u32,
}

/// `Vec<DVector<f64>>` as a list of lists of numbers.
mod vectors {
    use nalgebra::DVector;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[DVector<f64>], s: S) -> Result<S::Ok, S::Error> {
        let lists: Vec<&[f64]> = v.iter().map(|x| x.as_slice()).collect();
        lists.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<DVector<f64>>, D::Error> {
        let lists = Vec::<Vec<f64>>::deserialize(d)?;
        Ok(lists.into_iter().map(DVector::from_vec).collect())
    }
}

impl MpcSolution {
    pub fn horizon(&self) -> usize {
        self.u.len()
    }

    /// Makes `self` equal to `other`, in place where the sizes agree (no allocation).
    pub fn copy_from(&mut self, other: &MpcSolution) {
        fn blocks(dst: &mut Vec<DVector<f64>>, src: &[DVector<f64>]) {
            if dst.len() == src.len() && dst.iter().zip(src).all(|(d, s)| d.len() == s.len()) {
                for (d, s) in dst.iter_mut().zip(src) {
                    d.copy_from(s);
                }
            } else {
                *dst = src.to_vec();
            }
        }
        // (every field named: a new one is a compile error here, not a silent omission)
        let MpcSolution {
            u,
            x,
            lam,
            s,
            nu,
            eta,
            zeta,
            z_lo,
            z_hi,
            status,
            iterations,
            restarts,
            objective,
            residuals,
            active_set,
        } = other;
        blocks(&mut self.u, u);
        blocks(&mut self.x, x);
        blocks(&mut self.lam, lam);
        blocks(&mut self.s, s);
        blocks(&mut self.nu, nu);
        blocks(&mut self.eta, eta);
        blocks(&mut self.zeta, zeta);
        blocks(&mut self.z_lo, z_lo);
        blocks(&mut self.z_hi, z_hi);
        self.status = *status;
        self.iterations = *iterations;
        self.restarts = *restarts;
        self.objective = *objective;
        self.residuals = *residuals;
        self.active_set = *active_set;
    }

    /// The warm start for the next control step: everything moved one stage earlier, the last
    /// stage repeated.
    pub fn shifted(&self) -> MpcSolution {
        self.shifted_to(self.u.len())
    }

    /// The warm start for the next control step planned `h` steps ahead: everything moved one
    /// stage earlier, then the last stage repeated or the plan cut to `h` stages (a horizon
    /// that shrinks towards the episode's end, `MpcPolicy`'s `shrink_horizon`). `h` ≥ 1.
    pub fn shifted_to(&self, h: usize) -> MpcSolution {
        let h = h.max(1);
        // Stage k of the result is stage min(k + 1, last) of self (x has h + 1 stages).
        fn shift(v: &[DVector<f64>], len: usize) -> Vec<DVector<f64>> {
            (0..len)
                .map(|k| v[(k + 1).min(v.len() - 1)].clone())
                .collect()
        }
        MpcSolution {
            u: shift(&self.u, h),
            x: shift(&self.x, h + 1),
            lam: shift(&self.lam, h),
            s: shift(&self.s, h),
            nu: shift(&self.nu, h),
            eta: shift(&self.eta, h),
            zeta: shift(&self.zeta, h),
            z_lo: shift(&self.z_lo, h),
            z_hi: shift(&self.z_hi, h),
            ..self.clone()
        }
    }

    /// Checks that the point has the problem's horizon and dimensions and finite entries.
    pub fn check_fits(&self, p: &MpcProblem) -> Result<(), MpcError> {
        let h = p.horizon;
        let (nx, nu, nl) = (p.nx(), p.nu(), p.nl());
        let groups: [(&str, &Vec<DVector<f64>>, usize, usize); 9] = [
            ("u", &self.u, h, nu),
            ("x", &self.x, h + 1, nx),
            ("λ", &self.lam, h, nl),
            ("s", &self.s, h, nl),
            ("ν", &self.nu, h, nx),
            ("η", &self.eta, h, nl),
            ("ζ", &self.zeta, h, nl),
            ("z_lo", &self.z_lo, h, nu),
            ("z_hi", &self.z_hi, h, nu),
        ];
        for (name, v, len, dim) in groups {
            if v.len() != len {
                return Err(MpcError::WarmStart(format!(
                    "{name} has {} stages, expected {len}",
                    v.len()
                )));
            }
            for (k, e) in v.iter().enumerate() {
                if e.len() != dim {
                    return Err(MpcError::WarmStart(format!(
                        "{name}[{k}] has length {}, expected {dim}",
                        e.len()
                    )));
                }
                if e.iter().any(|v| !v.is_finite()) {
                    return Err(MpcError::WarmStart(format!("{name}[{k}] is not finite")));
                }
            }
        }
        Ok(())
    }
}
