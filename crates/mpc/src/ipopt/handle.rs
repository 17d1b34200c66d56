//! An IPOPT problem handle: created with this wrapper's callbacks, configured with the
//! options, run on a solve's context, its final point copied out ([`RawResult`]), freed on drop.

use std::ffi::CString;
use std::os::raw::c_void;

use ipopt_sys as sys;

use super::callbacks::{
    cb_bounds, cb_f, cb_g, cb_grad_f, cb_h, cb_init, cb_intermediate, cb_jac_g, cb_sizes, Ctx,
};
use super::IpoptOptions;
use crate::MpcError;

/// The name of an IPOPT return status.
pub(super) fn status_name(s: sys::CNLP_ApplicationReturnStatus) -> &'static str {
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
pub(super) struct Handle(sys::CNLP_ProblemPtr);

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
    pub(super) fn create() -> Result<Self, MpcError> {
        let mut raw: sys::CNLP_ProblemPtr = std::ptr::null_mut();
        // SAFETY: `raw` is a valid out-pointer; the callbacks are the extern "C" functions
        // of `callbacks`, whose signatures are ipopt-sys's callback types.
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
    pub(super) fn configure(&self, opts: &IpoptOptions, warm: bool) -> Result<(), MpcError> {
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
    pub(super) fn run(&self, ctx: &mut Ctx) -> Result<RawResult, MpcError> {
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
pub(super) struct RawResult {
    /// Variables (n).
    pub(super) z: Vec<f64>,
    /// Constraint multipliers (m).
    pub(super) y: Vec<f64>,
    /// Lower and upper bound multipliers (n each).
    pub(super) zl: Vec<f64>,
    pub(super) zu: Vec<f64>,
    pub(super) obj_val: f64,
    pub(super) status: sys::CNLP_ApplicationReturnStatus,
}
