//! The reference solver: IPOPT (Debian's coinor-libipopt-dev) through a thin safe wrapper over
//! `ipopt-sys`'s C interface, with exact sparse Jacobians and the exact Hessian of the
//! Lagrangian.
//!
//! Variables, stage by stage: [u_k, λ_k, s_k, x_{k+1}]; constraints: [dynamics (nx),
//! s-definition (nλ), complementarity λ∘s (nλ, both bounds ε)]; bounds u_lo <= u <= u_hi,
//! λ, s >= 0. Debian's MUMPS is not thread-safe, so every solve holds one global lock.
//!
//! # Safety
//!
//! Every `unsafe` block rests on the C interface's contract (ipopt-sys's `cnlp/src/c_api.h`
//! and `nlp.cpp`): the user-data pointer passed to `cnlp_solve` is handed unchanged to every
//! callback, and only during that call; each callback's array arguments point to IPOPT-owned
//! arrays of exactly the length its size arguments give (`n` variables, `m` constraints,
//! `nele` non-zeros), for the duration of the callback; and a solve's result points into
//! arrays the problem handle owns (lengths n and m once the problem's sizes were queried),
//! valid until the handle is freed. Callbacks never unwind into C: a panic there aborts.

use std::ffi::CString;
use std::os::raw::c_void;
use std::sync::Mutex;

use ipopt_sys as sys;
use nalgebra::DVector;

use crate::native::cold_start;
use crate::problem::{MpcProblem, MpcSolution, SolveStatus};
use crate::{kkt, MpcError, MpcSolver};

/// Serialises IPOPT solves process-wide (MUMPS is not thread-safe).
static IPOPT_LOCK: Mutex<()> = Mutex::new(());

/// IPOPT's "infinite" bound.
const INF: f64 = 2e19;

/// Options of [`IpoptSolver`].
#[derive(Clone, Debug)]
pub struct IpoptOptions {
    /// IPOPT's `tol` (scaled KKT error).
    pub tol: f64,
    pub max_iter: i32,
    /// IPOPT's `mu_init` for cold starts (its default: 0.1).
    pub mu_init: f64,
    /// With a warm start: IPOPT's `warm_start_init_point` with primal and dual values, and
    /// this initial barrier parameter.
    pub warm_mu_init: f64,
}

impl Default for IpoptOptions {
    fn default() -> Self {
        Self {
            tol: 1e-10,
            max_iter: 3000,
            mu_init: 0.1,
            warm_mu_init: 1e-6,
        }
    }
}

/// IPOPT as an [`MpcSolver`].
#[derive(Clone, Debug, Default)]
pub struct IpoptSolver {
    pub opts: IpoptOptions,
}

impl IpoptSolver {
    pub fn new(opts: IpoptOptions) -> Self {
        Self { opts }
    }
}

/// Index layout of the NLP.
struct Layout {
    h: usize,
    nx: usize,
    nu: usize,
    nl: usize,
}

impl Layout {
    fn of(p: &MpcProblem) -> Self {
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
    fn mc(&self) -> usize {
        self.nx + 2 * self.nl
    }
    fn n(&self) -> usize {
        self.h * self.ns()
    }
    fn m(&self) -> usize {
        self.h * self.mc()
    }
    fn u(&self, k: usize) -> usize {
        k * self.ns()
    }
    fn lam(&self, k: usize) -> usize {
        k * self.ns() + self.nu
    }
    fn s(&self, k: usize) -> usize {
        k * self.ns() + self.nu + self.nl
    }
    /// Column of x_k for k >= 1 (x_0 is data).
    fn x(&self, k: usize) -> usize {
        (k - 1) * self.ns() + self.nu + 2 * self.nl
    }

    /// (u, λ, s, x) from IPOPT's variable vector (x includes x_0).
    fn unpack(&self, p: &MpcProblem, z: &[f64]) -> [Vec<DVector<f64>>; 4] {
        let seg = |o: usize, n: usize| DVector::from_column_slice(&z[o..o + n]);
        let u = (0..self.h).map(|k| seg(self.u(k), self.nu)).collect();
        let lam = (0..self.h).map(|k| seg(self.lam(k), self.nl)).collect();
        let s = (0..self.h).map(|k| seg(self.s(k), self.nl)).collect();
        let mut x = vec![p.x0.clone()];
        x.extend((1..=self.h).map(|k| seg(self.x(k), self.nx)));
        [u, lam, s, x]
    }

    fn pack(&self, sol: &MpcSolution, z: &mut [f64]) {
        for k in 0..self.h {
            z[self.u(k)..self.u(k) + self.nu].copy_from_slice(sol.u[k].as_slice());
            z[self.lam(k)..self.lam(k) + self.nl].copy_from_slice(sol.lam[k].as_slice());
            z[self.s(k)..self.s(k) + self.nl].copy_from_slice(sol.s[k].as_slice());
            z[self.x(k + 1)..self.x(k + 1) + self.nx].copy_from_slice(sol.x[k + 1].as_slice());
        }
    }

    /// (row, col) of every Jacobian entry, in the order values are written.
    fn jac_structure(&self) -> Vec<(usize, usize)> {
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

    fn hess_structure(&self) -> Vec<(usize, usize)> {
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

struct Ctx<'a> {
    p: &'a MpcProblem,
    lay: Layout,
    init: MpcSolution,
    warm: bool,
    iterations: usize,
}

/// The solve's [`Ctx`] from IPOPT's user-data pointer.
///
/// # Safety
///
/// `user` must be the `&mut Ctx` that [`Handle::run`] passed to `cnlp_solve`, called from
/// within that solve (IPOPT calls back on the solving thread, one callback at a time, so
/// the exclusive borrow is not aliased).
unsafe fn ctx<'a>(user: *mut c_void) -> &'a mut Ctx<'a> {
    // SAFETY: the caller's contract above; `user` is non-null and points to a live Ctx.
    unsafe { &mut *(user as *mut Ctx<'a>) }
}

unsafe extern "C" fn cb_sizes(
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

unsafe extern "C" fn cb_init(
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

unsafe extern "C" fn cb_bounds(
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

unsafe extern "C" fn cb_f(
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

unsafe extern "C" fn cb_grad_f(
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

unsafe extern "C" fn cb_g(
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

unsafe extern "C" fn cb_jac_g(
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

unsafe extern "C" fn cb_h(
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

unsafe extern "C" fn cb_intermediate(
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

fn status_name(s: sys::CNLP_ApplicationReturnStatus) -> &'static str {
    match s {
        2 => "infeasible problem detected",
        3 => "search direction becomes too small",
        4 => "diverging iterates",
        5 => "user requested stop",
        6 => "feasible point found",
        -1 => "maximum iterations exceeded",
        -2 => "restoration failed",
        -3 => "error in step computation",
        -4 => "maximum CPU time exceeded",
        -10 => "not enough degrees of freedom",
        -11 => "invalid problem definition",
        -12 => "invalid option",
        -13 => "invalid number detected",
        -100 => "unrecoverable exception",
        -101 => "non-IPOPT exception thrown",
        -102 => "insufficient memory",
        _ => "internal error",
    }
}

/// An IPOPT problem handle, freed on drop.
struct Handle(sys::CNLP_ProblemPtr);

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: self.0 came from a successful cnlp_create_problem and is freed only here.
        unsafe { sys::cnlp_free_problem(self.0) }
    }
}

impl Handle {
    fn str_opt(&self, k: &str, v: &str) -> Result<(), MpcError> {
        let (ck, cv) = (CString::new(k).unwrap(), CString::new(v).unwrap());
        // SAFETY: a live handle and NUL-terminated strings that outlive the call.
        if unsafe { sys::cnlp_add_str_option(self.0, ck.as_ptr(), cv.as_ptr()) } == 0 {
            return Err(MpcError::Problem(format!(
                "IPOPT rejected option {k} = {v}"
            )));
        }
        Ok(())
    }
    fn num_opt(&self, k: &str, v: f64) -> Result<(), MpcError> {
        let ck = CString::new(k).unwrap();
        // SAFETY: a live handle and NUL-terminated strings that outlive the call.
        if unsafe { sys::cnlp_add_num_option(self.0, ck.as_ptr(), v) } == 0 {
            return Err(MpcError::Problem(format!(
                "IPOPT rejected option {k} = {v}"
            )));
        }
        Ok(())
    }
    fn int_opt(&self, k: &str, v: i32) -> Result<(), MpcError> {
        let ck = CString::new(k).unwrap();
        // SAFETY: a live handle and NUL-terminated strings that outlive the call.
        if unsafe { sys::cnlp_add_int_option(self.0, ck.as_ptr(), v) } == 0 {
            return Err(MpcError::Problem(format!(
                "IPOPT rejected option {k} = {v}"
            )));
        }
        Ok(())
    }
}

impl Handle {
    /// A new IPOPT problem with this module's callbacks (including the per-iteration one).
    fn create() -> Result<Self, MpcError> {
        let mut raw: sys::CNLP_ProblemPtr = std::ptr::null_mut();
        // SAFETY: `raw` is a valid out-pointer; the callbacks are the extern "C" functions
        // above, whose signatures are ipopt-sys's callback types.
        let created = unsafe {
            sys::cnlp_create_problem(
                &mut raw,
                0,
                Some(cb_sizes),
                Some(cb_init),
                Some(cb_bounds),
                Some(cb_f),
                Some(cb_g),
                Some(cb_grad_f),
                Some(cb_jac_g),
                Some(cb_h),
                None,
            )
        };
        if created != sys::CNLP_CreateProblemStatus_CNLP_SUCCESS || raw.is_null() {
            return Err(MpcError::Problem(format!(
                "IPOPT could not create the problem (status {created})"
            )));
        }
        let handle = Handle(raw);
        // SAFETY: a live handle and a callback of the intermediate-callback type.
        unsafe { sys::cnlp_set_intermediate_callback(handle.0, Some(cb_intermediate)) };
        Ok(handle)
    }

    /// Sets IPOPT's options: silent, the tolerances and limits of `opts`, no bound
    /// relaxation, and a cold or a warm start.
    fn configure(&self, opts: &IpoptOptions, warm: bool) -> Result<(), MpcError> {
        self.int_opt("print_level", 0)?;
        self.str_opt("sb", "yes")?;
        self.num_opt("tol", opts.tol)?;
        self.int_opt("max_iter", opts.max_iter)?;
        // IPOPT relaxes bounds by 1e-8 by default; solve the NLP exactly as posed.
        self.num_opt("bound_relax_factor", 0.0)?;
        if !warm {
            self.num_opt("mu_init", opts.mu_init)?;
        }
        if warm {
            self.str_opt("warm_start_init_point", "yes")?;
            self.num_opt("mu_init", opts.warm_mu_init)?;
            self.num_opt("warm_start_bound_push", 1e-9)?;
            self.num_opt("warm_start_bound_frac", 1e-9)?;
            self.num_opt("warm_start_slack_bound_push", 1e-9)?;
            self.num_opt("warm_start_slack_bound_frac", 1e-9)?;
            self.num_opt("warm_start_mult_bound_push", 1e-9)?;
        }
        Ok(())
    }

    /// Runs IPOPT on the problem of `ctx` and copies its final point out of the handle;
    /// errors when IPOPT returned no point at all.
    fn run(&self, ctx: &mut Ctx) -> Result<RawResult, MpcError> {
        // SAFETY: a live handle; `ctx` outlives the call and is touched by nothing else
        // while IPOPT calls back into it (see `ctx`).
        let result = unsafe { sys::cnlp_solve(self.0, ctx as *mut Ctx as *mut c_void) };
        let (n, m) = (ctx.lay.n(), ctx.lay.m());
        let data = result.data;
        // The result's arrays are the handle's, sized n and m once IPOPT queried the problem's
        // sizes; a solve that failed before that (IPOPT's initialisation) leaves them empty,
        // their pointers null.
        if [data.x, data.mult_g, data.mult_x_L, data.mult_x_U]
            .iter()
            .any(|ptr| ptr.is_null())
        {
            return Err(MpcError::Problem(format!(
                "IPOPT returned no solution ({})",
                status_name(result.status)
            )));
        }
        // SAFETY: non-null arrays of n and m entries owned by this handle, alive while `self`
        // is borrowed; copied out before it can be dropped.
        let (z, y, zl, zu) = unsafe {
            (
                std::slice::from_raw_parts(data.x, n).to_vec(),
                std::slice::from_raw_parts(data.mult_g, m).to_vec(),
                std::slice::from_raw_parts(data.mult_x_L, n).to_vec(),
                std::slice::from_raw_parts(data.mult_x_U, n).to_vec(),
            )
        };
        Ok(RawResult {
            z,
            y,
            zl,
            zu,
            obj_val: result.obj_val,
            status: result.status,
        })
    }
}

/// IPOPT's final point, copied out of the problem handle.
struct RawResult {
    /// Variables (n).
    z: Vec<f64>,
    /// Constraint multipliers (m).
    y: Vec<f64>,
    /// Lower and upper bound multipliers (n each).
    zl: Vec<f64>,
    zu: Vec<f64>,
    obj_val: f64,
    status: sys::CNLP_ApplicationReturnStatus,
}

impl IpoptSolver {
    /// The starting point: the warm start with x_0 of `p`, or a cold start.
    fn initial_point(p: &MpcProblem, warm: Option<&MpcSolution>) -> Result<MpcSolution, MpcError> {
        Ok(match warm {
            Some(w) => {
                w.check_fits(p)?;
                let mut w = w.clone();
                w.x[0] = p.x0.clone();
                w
            }
            None => cold_start(p, p.eps.max(0.1), 0.1),
        })
    }
}

impl Layout {
    /// The primal-dual point of IPOPT's result (bound duals 0 on infinite bounds), with
    /// status [`SolveStatus::Optimal`] and the objective IPOPT reported; residuals unset.
    fn solution(&self, p: &MpcProblem, raw: &RawResult, iterations: usize) -> MpcSolution {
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

/// The solve's outcome from IPOPT's return status: the solution (marked acceptable when
/// IPOPT only reached its acceptable level) or a not-converged error with its residuals.
fn outcome(
    mut sol: MpcSolution,
    status: sys::CNLP_ApplicationReturnStatus,
) -> Result<MpcSolution, MpcError> {
    match status {
        sys::CNLP_ApplicationReturnStatus_CNLP_SOLVE_SUCCEEDED => Ok(sol),
        sys::CNLP_ApplicationReturnStatus_CNLP_SOLVED_TO_ACCEPTABLE_LEVEL => {
            sol.status = SolveStatus::Acceptable;
            Ok(sol)
        }
        st => Err(MpcError::NotConverged {
            solver: "ipopt",
            iterations: sol.iterations,
            reason: status_name(st).into(),
            primal: sol.residuals.primal,
            dual: sol.residuals.dual,
        }),
    }
}

impl MpcSolver for IpoptSolver {
    fn name(&self) -> &'static str {
        "ipopt"
    }

    fn solve(
        &mut self,
        p: &MpcProblem,
        warm: Option<&MpcSolution>,
    ) -> Result<MpcSolution, MpcError> {
        p.validate()?;
        let init = Self::initial_point(p, warm)?;
        let mut ctx = Ctx {
            p,
            lay: Layout::of(p),
            init,
            warm: warm.is_some(),
            iterations: 0,
        };
        let guard = IPOPT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let handle = Handle::create()?;
        handle.configure(&self.opts, ctx.warm)?;
        let raw = handle.run(&mut ctx)?;
        drop(handle);
        drop(guard);
        let mut sol = ctx.lay.solution(p, &raw, ctx.iterations);
        sol.residuals = kkt::kkt_residuals(p, &sol);
        sol.objective = p.objective(&sol.x, &sol.u);
        outcome(sol, raw.status)
    }
}
