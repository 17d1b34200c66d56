//! IPOPT's callbacks (sizes, starting point, bounds, objective, constraints, their
//! derivatives, the per-iteration report) over the solve's context [`Ctx`]; the `unsafe`
//! contract they rest on is the module's (`crate::ipopt`).

use std::os::raw::c_void;

use ipopt_sys as sys;

use super::layout::Layout;
use crate::problem::{MpcProblem, MpcSolution};

/// IPOPT's "infinite" bound.
const INF: f64 = 2e19;

/// What the callbacks of one solve share: the problem, its layout, the starting point, and
/// the iterations IPOPT reported.
pub(super) struct Ctx<'a> {
    pub(super) p: &'a MpcProblem,
    pub(super) lay: Layout,
    pub(super) init: MpcSolution,
    pub(super) warm: bool,
    pub(super) iterations: usize,
}

/// The solve's [`Ctx`] from IPOPT's user-data pointer.
///
/// # Safety
///
/// `user` must be the `&mut Ctx` that [`Handle::run`] passed to `cnlp_solve`, called from
/// within that solve (IPOPT calls back on the solving thread, one callback at a time, so
/// the exclusive borrow is not aliased).
///
/// [`Handle::run`]: super::handle::Handle::run
unsafe fn ctx<'a>(user: *mut c_void) -> &'a mut Ctx<'a> {
    // SAFETY: the caller's contract above; `user` is non-null and points to a live Ctx.
    unsafe { &mut *(user as *mut Ctx<'a>) }
}

pub(super) unsafe extern "C" fn cb_sizes(
    n: *mut sys::CNLP_Index,
    m: *mut sys::CNLP_Index,
    nnz_jac: *mut sys::CNLP_Index,
    nnz_h: *mut sys::CNLP_Index,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: n, m, nnz_jac and nnz_h are IPOPT's out-parameters (valid for writes); `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        *n = c.lay.n() as i32;
        *m = c.lay.m() as i32;
        *nnz_jac = c.lay.jac_structure().len() as i32;
        *nnz_h = c.lay.hess_structure().len() as i32;
    }
    1
}

pub(super) unsafe extern "C" fn cb_init(
    n: sys::CNLP_Index,
    init_x: sys::CNLP_Bool,
    x: *mut sys::CNLP_Number,
    init_z: sys::CNLP_Bool,
    z_l: *mut sys::CNLP_Number,
    z_u: *mut sys::CNLP_Number,
    m: sys::CNLP_Index,
    init_lambda: sys::CNLP_Bool,
    lambda: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: x, z_l, z_u have n entries and lambda m (IPOPT's starting-point arrays, written only when asked for); `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let lay = &c.lay;
        let sol = &c.init;
        if init_x != 0 {
            lay.pack(sol, std::slice::from_raw_parts_mut(x, n as usize));
        }
        if init_z != 0 {
            let zl = std::slice::from_raw_parts_mut(z_l, n as usize);
            let zu = std::slice::from_raw_parts_mut(z_u, n as usize);
            zl.fill(0.0);
            zu.fill(0.0);
            for k in 0..lay.h {
                for i in 0..lay.nu {
                    zl[lay.u(k) + i] = sol.z_lo[k][i];
                    zu[lay.u(k) + i] = sol.z_hi[k][i];
                }
                for i in 0..lay.nl {
                    zl[lay.lam(k) + i] = 1e-9 / sol.lam[k][i].max(1e-12);
                    zl[lay.s(k) + i] = 1e-9 / sol.s[k][i].max(1e-12);
                }
            }
        }
        if init_lambda != 0 {
            let y = std::slice::from_raw_parts_mut(lambda, m as usize);
            for k in 0..lay.h {
                let o = k * lay.mc();
                y[o..o + lay.nx].copy_from_slice(sol.nu[k].as_slice());
                y[o + lay.nx..o + lay.nx + lay.nl].copy_from_slice(sol.eta[k].as_slice());
                y[o + lay.nx + lay.nl..o + lay.mc()].copy_from_slice(sol.zeta[k].as_slice());
            }
        }
    }
    1
}

pub(super) unsafe extern "C" fn cb_bounds(
    n: sys::CNLP_Index,
    x_l: *mut sys::CNLP_Number,
    x_u: *mut sys::CNLP_Number,
    m: sys::CNLP_Index,
    g_l: *mut sys::CNLP_Number,
    g_u: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: x_l, x_u have n entries and g_l, g_u m; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let (lay, p) = (&c.lay, c.p);
        let xl = std::slice::from_raw_parts_mut(x_l, n as usize);
        let xu = std::slice::from_raw_parts_mut(x_u, n as usize);
        xl.fill(-INF);
        xu.fill(INF);
        for k in 0..lay.h {
            for i in 0..lay.nu {
                xl[lay.u(k) + i] = p.u_lo[i].max(-INF);
                xu[lay.u(k) + i] = p.u_hi[i].min(INF);
            }
            for i in 0..lay.nl {
                xl[lay.lam(k) + i] = 0.0;
                xl[lay.s(k) + i] = 0.0;
            }
        }
        let gl = std::slice::from_raw_parts_mut(g_l, m as usize);
        let gu = std::slice::from_raw_parts_mut(g_u, m as usize);
        gl.fill(0.0);
        gu.fill(0.0);
        for k in 0..lay.h {
            let o = k * lay.mc() + lay.nx + lay.nl;
            gl[o..o + lay.nl].fill(p.eps);
            gu[o..o + lay.nl].fill(p.eps);
        }
    }
    1
}

pub(super) unsafe extern "C" fn cb_f(
    n: sys::CNLP_Index,
    x: *const sys::CNLP_Number,
    _new_x: sys::CNLP_Bool,
    obj: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: x has n entries and obj is an out-parameter; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let [u, _, _, xs] = c.lay.unpack(c.p, std::slice::from_raw_parts(x, n as usize));
        *obj = c.p.objective(&xs, &u);
    }
    1
}

pub(super) unsafe extern "C" fn cb_grad_f(
    n: sys::CNLP_Index,
    x: *const sys::CNLP_Number,
    _new_x: sys::CNLP_Bool,
    grad: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: x and grad have n entries; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let (lay, p) = (&c.lay, c.p);
        let [u, _, _, xs] = lay.unpack(p, std::slice::from_raw_parts(x, n as usize));
        let g = std::slice::from_raw_parts_mut(grad, n as usize);
        g.fill(0.0);
        for k in 0..lay.h {
            let gu = 2.0 * &p.cost.r * &u[k];
            g[lay.u(k)..lay.u(k) + lay.nu].copy_from_slice(gu.as_slice());
            let w = if k + 1 == lay.h {
                &p.cost.q_f
            } else {
                &p.cost.q
            };
            let gx = 2.0 * w * (&xs[k + 1] - &p.cost.x_ref);
            g[lay.x(k + 1)..lay.x(k + 1) + lay.nx].copy_from_slice(gx.as_slice());
        }
    }
    1
}

pub(super) unsafe extern "C" fn cb_g(
    n: sys::CNLP_Index,
    x: *const sys::CNLP_Number,
    _new_x: sys::CNLP_Bool,
    m: sys::CNLP_Index,
    g: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: x has n entries and g m; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let (lay, p) = (&c.lay, c.p);
        let [u, lam, s, xs] = lay.unpack(p, std::slice::from_raw_parts(x, n as usize));
        let g = std::slice::from_raw_parts_mut(g, m as usize);
        let l = &p.lcs;
        for k in 0..lay.h {
            let o = k * lay.mc();
            let dy = l.step_with(&xs[k], &u[k], &lam[k]) - &xs[k + 1];
            let sd = l.lcp_offset(&xs[k], &u[k]) + &l.f * &lam[k] - &s[k];
            let co = lam[k].component_mul(&s[k]);
            g[o..o + lay.nx].copy_from_slice(dy.as_slice());
            g[o + lay.nx..o + lay.nx + lay.nl].copy_from_slice(sd.as_slice());
            g[o + lay.nx + lay.nl..o + lay.mc()].copy_from_slice(co.as_slice());
        }
    }
    1
}

/// Writes a sparsity structure, the (row, column) of each nonzero, into IPOPT's arrays.
///
/// # Safety
/// `i_row` and `j_col` point to `nele` writable indices each (IPOPT's structure call), and
/// `nele` is the structure's length.
unsafe fn write_structure(
    i_row: *mut sys::CNLP_Index,
    j_col: *mut sys::CNLP_Index,
    nele: sys::CNLP_Index,
    entries: Vec<(usize, usize)>,
) {
    // SAFETY: the caller's contract above.
    let (rows, cols) = unsafe {
        (
            std::slice::from_raw_parts_mut(i_row, nele as usize),
            std::slice::from_raw_parts_mut(j_col, nele as usize),
        )
    };
    for (e, (r, c)) in entries.into_iter().enumerate() {
        rows[e] = r as i32;
        cols[e] = c as i32;
    }
}

pub(super) unsafe extern "C" fn cb_jac_g(
    n: sys::CNLP_Index,
    x: *const sys::CNLP_Number,
    _new_x: sys::CNLP_Bool,
    _m: sys::CNLP_Index,
    nele: sys::CNLP_Index,
    i_row: *mut sys::CNLP_Index,
    j_col: *mut sys::CNLP_Index,
    values: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: i_row, j_col (structure call, values null) or x (n) and values (nele = the structure's length) are IPOPT's arrays; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let (lay, p) = (&c.lay, c.p);
        if values.is_null() {
            write_structure(i_row, j_col, nele, lay.jac_structure());
            return 1;
        }
        let [_, lam, s, _] = lay.unpack(p, std::slice::from_raw_parts(x, n as usize));
        let v = std::slice::from_raw_parts_mut(values, nele as usize);
        let l = &p.lcs;
        let mut e = 0;
        let mut put = |val: f64| {
            v[e] = val;
            e += 1;
        };
        for k in 0..lay.h {
            for (mx, mu, ml) in [(&l.a, &l.b, &l.c), (&l.dd, &l.e, &l.f)] {
                for i in 0..mx.nrows() {
                    if k >= 1 {
                        for j in 0..lay.nx {
                            put(mx[(i, j)]);
                        }
                    }
                    for j in 0..lay.nu {
                        put(mu[(i, j)]);
                    }
                    for j in 0..lay.nl {
                        put(ml[(i, j)]);
                    }
                    put(-1.0);
                }
            }
            for i in 0..lay.nl {
                put(s[k][i]);
                put(lam[k][i]);
            }
        }
    }
    1
}

pub(super) unsafe extern "C" fn cb_h(
    _n: sys::CNLP_Index,
    _x: *const sys::CNLP_Number,
    _new_x: sys::CNLP_Bool,
    obj_factor: sys::CNLP_Number,
    m: sys::CNLP_Index,
    lambda: *const sys::CNLP_Number,
    _new_lambda: sys::CNLP_Bool,
    nele: sys::CNLP_Index,
    i_row: *mut sys::CNLP_Index,
    j_col: *mut sys::CNLP_Index,
    values: *mut sys::CNLP_Number,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: i_row, j_col (structure call, values null) or lambda (m) and values (nele) are IPOPT's arrays; `user` is the solve's Ctx.
    unsafe {
        let c = ctx(user);
        let (lay, p) = (&c.lay, c.p);
        if values.is_null() {
            write_structure(i_row, j_col, nele, lay.hess_structure());
            return 1;
        }
        let y = std::slice::from_raw_parts(lambda, m as usize);
        let v = std::slice::from_raw_parts_mut(values, nele as usize);
        let mut e = 0;
        for k in 0..lay.h {
            for i in 0..lay.nu {
                for j in 0..=i {
                    v[e] = obj_factor * 2.0 * p.cost.r[(i, j)];
                    e += 1;
                }
            }
            // ∂²(ζ_i λ_i s_i)/∂s_i∂λ_i = ζ_i
            for i in 0..lay.nl {
                v[e] = y[k * lay.mc() + lay.nx + lay.nl + i];
                e += 1;
            }
            let w = if k + 1 == lay.h {
                &p.cost.q_f
            } else {
                &p.cost.q
            };
            for i in 0..lay.nx {
                for j in 0..=i {
                    v[e] = obj_factor * 2.0 * w[(i, j)];
                    e += 1;
                }
            }
        }
    }
    1
}

pub(super) unsafe extern "C" fn cb_intermediate(
    _alg_mod: sys::CNLP_AlgorithmMode,
    iter_count: sys::CNLP_Index,
    _obj: sys::CNLP_Number,
    _inf_pr: sys::CNLP_Number,
    _inf_du: sys::CNLP_Number,
    _mu: sys::CNLP_Number,
    _d_norm: sys::CNLP_Number,
    _reg: sys::CNLP_Number,
    _alpha_du: sys::CNLP_Number,
    _alpha_pr: sys::CNLP_Number,
    _ls: sys::CNLP_Index,
    user: sys::CNLP_UserDataPtr,
) -> sys::CNLP_Bool {
    // SAFETY: `user` is the solve's Ctx.
    unsafe {
        ctx(user).iterations = iter_count.max(0) as usize;
    }
    1
}
