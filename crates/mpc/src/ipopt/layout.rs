//! The NLP's index layout in IPOPT's vectors: variables [u_k, λ_k, s_k, x_{k+1}] and
//! constraints [dynamics, s-definition, complementarity] stage by stage, the sparsity
//! structures, and the conversions to and from [`MpcSolution`].

use nalgebra::DVector;

use super::handle::RawResult;
use crate::problem::{MpcProblem, MpcSolution, SolveStatus};

/// Index layout of the NLP.
pub(super) struct Layout {
    pub(super) h: usize,
    pub(super) nx: usize,
    pub(super) nu: usize,
    pub(super) nl: usize,
}

impl Layout {
    pub(super) fn of(p: &MpcProblem) -> Self {
        Self {
            h: p.horizon,
            nx: p.nx(),
            nu: p.nu(),
            nl: p.nl(),
        }
    }
    fn ns(&self) -> usize {
        self.nu + 2 * self.nl + self.nx
    }
    pub(super) fn mc(&self) -> usize {
        self.nx + 2 * self.nl
    }
    pub(super) fn n(&self) -> usize {
        self.h * self.ns()
    }
    pub(super) fn m(&self) -> usize {
        self.h * self.mc()
    }
    pub(super) fn u(&self, k: usize) -> usize {
        k * self.ns()
    }
    pub(super) fn lam(&self, k: usize) -> usize {
        k * self.ns() + self.nu
    }
    pub(super) fn s(&self, k: usize) -> usize {
        k * self.ns() + self.nu + self.nl
    }
    /// Column of x_k for k >= 1 (x_0 is data).
    pub(super) fn x(&self, k: usize) -> usize {
        (k - 1) * self.ns() + self.nu + 2 * self.nl
    }

    /// (u, λ, s, x) from IPOPT's variable vector (x includes x_0).
    pub(super) fn unpack(&self, p: &MpcProblem, z: &[f64]) -> [Vec<DVector<f64>>; 4] {
        let seg = |o: usize, n: usize| DVector::from_column_slice(&z[o..o + n]);
        let u = (0..self.h).map(|k| seg(self.u(k), self.nu)).collect();
        let lam = (0..self.h).map(|k| seg(self.lam(k), self.nl)).collect();
        let s = (0..self.h).map(|k| seg(self.s(k), self.nl)).collect();
        let mut x = vec![p.x0.clone()];
        x.extend((1..=self.h).map(|k| seg(self.x(k), self.nx)));
        [u, lam, s, x]
    }

    pub(super) fn pack(&self, sol: &MpcSolution, z: &mut [f64]) {
        for k in 0..self.h {
            z[self.u(k)..self.u(k) + self.nu].copy_from_slice(sol.u[k].as_slice());
            z[self.lam(k)..self.lam(k) + self.nl].copy_from_slice(sol.lam[k].as_slice());
            z[self.s(k)..self.s(k) + self.nl].copy_from_slice(sol.s[k].as_slice());
            z[self.x(k + 1)..self.x(k + 1) + self.nx].copy_from_slice(sol.x[k + 1].as_slice());
        }
    }

    /// (row, col) of every Jacobian entry, in the order values are written.
    pub(super) fn jac_structure(&self) -> Vec<(usize, usize)> {
        let (nx, nu, nl) = (self.nx, self.nu, self.nl);
        let mut e = Vec::new();
        for k in 0..self.h {
            let r_dyn = k * self.mc();
            let r_sdef = r_dyn + nx;
            let r_comp = r_sdef + nl;
            for (r0, nr) in [(r_dyn, nx), (r_sdef, nl)] {
                for i in 0..nr {
                    if k >= 1 {
                        for j in 0..nx {
                            e.push((r0 + i, self.x(k) + j));
                        }
                    }
                    for j in 0..nu {
                        e.push((r0 + i, self.u(k) + j));
                    }
                    for j in 0..nl {
                        e.push((r0 + i, self.lam(k) + j));
                    }
                    // −x_{k+1} or −s_k
                    let own = if r0 == r_dyn {
                        self.x(k + 1)
                    } else {
                        self.s(k)
                    };
                    e.push((r0 + i, own + i));
                }
            }
            for i in 0..nl {
                e.push((r_comp + i, self.lam(k) + i));
                e.push((r_comp + i, self.s(k) + i));
            }
        }
        e
    }

    pub(super) fn hess_structure(&self) -> Vec<(usize, usize)> {
        let mut e = Vec::new();
        for k in 0..self.h {
            for i in 0..self.nu {
                for j in 0..=i {
                    e.push((self.u(k) + i, self.u(k) + j));
                }
            }
            for i in 0..self.nl {
                e.push((self.s(k) + i, self.lam(k) + i));
            }
            for i in 0..self.nx {
                for j in 0..=i {
                    e.push((self.x(k + 1) + i, self.x(k + 1) + j));
                }
            }
        }
        e
    }
}

impl Layout {
    /// The primal-dual point of IPOPT's result (bound duals 0 on infinite bounds), with
    /// status [`SolveStatus::Optimal`] and the objective IPOPT reported; residuals unset.
    pub(super) fn solution(
        &self,
        p: &MpcProblem,
        raw: &RawResult,
        iterations: usize,
    ) -> MpcSolution {
        let [u, lam, s, x] = self.unpack(p, &raw.z);
        let y = &raw.y;
        let seg = |v: &[f64], o: usize, len: usize| DVector::from_column_slice(&v[o..o + len]);
        let bound_dual = |v: &[f64], bound: &DVector<f64>, k: usize| {
            DVector::from_fn(self.nu, |i, _| {
                if bound[i].is_finite() {
                    v[self.u(k) + i]
                } else {
                    0.0
                }
            })
        };
        MpcSolution {
            u,
            x,
            lam,
            s,
            nu: (0..self.h)
                .map(|k| seg(y, k * self.mc(), self.nx))
                .collect(),
            eta: (0..self.h)
                .map(|k| seg(y, k * self.mc() + self.nx, self.nl))
                .collect(),
            zeta: (0..self.h)
                .map(|k| seg(y, k * self.mc() + self.nx + self.nl, self.nl))
                .collect(),
            z_lo: (0..self.h)
                .map(|k| bound_dual(&raw.zl, &p.u_lo, k))
                .collect(),
            z_hi: (0..self.h)
                .map(|k| bound_dual(&raw.zu, &p.u_hi, k))
                .collect(),
            status: SolveStatus::Optimal,
            iterations,
            restarts: 0,
            objective: raw.obj_val,
            residuals: Default::default(),
            active_set: Default::default(),
        }
    }
}
