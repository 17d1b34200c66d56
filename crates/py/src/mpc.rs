//! `lcsrl.Mpc`: the LCS-MPC policy of `learn::policy::MpcPolicy` (paper eq. 3 with the
//! task's cost, eq. 13), its solutions, and the VJP of the first action with respect to Θ
//! and x₀ (`mpc::vjp_theta_x0`), for NumPy and for the JAX function of `lcsrl.jax`.

use std::sync::{Arc, Mutex};

use learn::config::MpcSettings;
use learn::policy::{Bounds, MpcPolicy};
use mpc::{MpcProblem, MpcSolution};
use nalgebra::DVector;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trifinger::{CostWeights, Goal, NU, NX};

use crate::arrays::{stack, vec1, vector};
use crate::errors::{learn_err, mpc_err, value_err};
use crate::model::PyLcs;
use crate::task::PyTask;

/// What an `Mpc` plans with, shared (not copied) by its solutions.
struct Shared {
    params: lcs::LcsParams,
    weights: CostWeights,
    settings: MpcSettings,
    bounds: Bounds,
}

impl Shared {
    fn policy(&self, params: &lcs::LcsParams) -> PyResult<MpcPolicy> {
        MpcPolicy::new(params.to_lcs(), &self.weights, &self.settings, &self.bounds)
            .map_err(learn_err)
    }
}

/// A converged LCS-MPC solution: the plan, how the solve went, and the VJP at it.
#[pyclass(name = "MpcSolution", module = "lcsrl", frozen)]
pub struct PySolution {
    shared: Arc<Shared>,
    /// The state and goal solved at (the problem is rebuilt from them for a VJP).
    x0: Vec<f64>,
    goal: Goal,
    sol: MpcSolution,
}

impl PySolution {
    /// The problem this solution solves.
    fn problem(&self) -> PyResult<MpcProblem> {
        let mut pol = self.shared.policy(&self.shared.params)?;
        Ok(pol.problem_at(&self.x0, &self.goal).clone())
    }
}

#[pymethods]
impl PySolution {
    /// The first action u₀* (nu,): the MPC's action.
    #[getter]
    fn u0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.sol.u[0].as_slice().to_vec())
    }
    /// The planned inputs u₀..u_{H−1}, (H, nu).
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        stack(py, &self.sol.u, NU)
    }
    /// The planned states x₀..x_H, (H+1, nx).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        stack(py, &self.sol.x, NX)
    }
    /// The planned contact forces λ₀..λ_{H−1}, (H, nλ).
    #[getter]
    fn lam<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        stack(py, &self.sol.lam, self.shared.params.dims().nl)
    }
    /// "optimal" (KKT residuals below the solver's tolerance) or "acceptable" (below the
    /// looser one).
    #[getter]
    fn status(&self) -> &'static str {
        match self.sol.status {
            mpc::SolveStatus::Optimal => "optimal",
            mpc::SolveStatus::Acceptable => "acceptable",
        }
    }
    /// Newton iterations, over every start tried.
    #[getter]
    fn iterations(&self) -> usize {
        self.sol.iterations
    }
    /// Starting points that failed before this solution (0: the first converged).
    #[getter]
    fn restarts(&self) -> usize {
        self.sol.restarts
    }
    /// The objective at the solution.
    #[getter]
    fn objective(&self) -> f64 {
        self.sol.objective
    }
    /// Infinity norms of the KKT conditions: `primal`, `dual`, `complementarity`.
    #[getter]
    fn residuals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.sol.residuals;
        let d = PyDict::new(py);
        d.set_item("primal", r.primal)?;
        d.set_item("dual", r.dual)?;
        d.set_item("complementarity", r.complementarity)?;
        Ok(d)
    }
    /// The horizon H.
    #[getter]
    fn horizon(&self) -> usize {
        self.sol.horizon()
    }

    /// (wᵀ du₀*/dΘ (n_params,), wᵀ du₀*/dx₀ (nx,), wᵀ du₀*/dgoal (3,)) by the
    /// implicit-function theorem at this solution (input bounds that are active pin their
    /// components: zero sensitivity).
    fn vjp<'py>(&self, py: Python<'py>, w: &Bound<'py, PyAny>) -> PyResult<Vjp<'py>> {
        let w = DVector::from_vec(vector(w, "w", NU)?);
        let problem = self.problem()?;
        let (gt, gx, gref) = py
            .detach(|| mpc::vjp_theta_x0(&problem, &self.sol, &self.shared.params, &w))
            .map_err(mpc_err)?;
        Ok((
            vec1(py, gt),
            vec1(py, gx.as_slice().to_vec()),
            vec1(py, goal_grad(&gref).to_vec()),
        ))
    }

    /// du₀*/dΘ as an (nu, n_params) array.
    fn jacobian_theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let problem = self.problem()?;
        let j = py
            .detach(|| mpc::jacobian_theta(&problem, &self.sol, &self.shared.params))
            .map_err(mpc_err)?;
        Ok(crate::arrays::mat(py, &j))
    }

    fn __repr__(&self) -> String {
        format!(
            "MpcSolution(status={:?}, iterations={}, objective={:.6e}, u0={:?})",
            self.status(),
            self.sol.iterations,
            self.sol.objective,
            self.sol.u[0].as_slice()
        )
    }
}

/// A VJP's three parts: with respect to Θ, x₀ and the goal.
type Vjp<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

/// wᵀ du₀*/d(goal) from wᵀ du₀*/dx_ref by the chain rule through `learn::cost::x_ref_for_goal`
/// (linear in the goal: its columns are the images of the unit goals).
fn goal_grad(g_ref: &DVector<f64>) -> [f64; 3] {
    let cols = [
        learn::cost::x_ref_for_goal([1.0, 0.0], 0.0),
        learn::cost::x_ref_for_goal([0.0, 1.0], 0.0),
        learn::cost::x_ref_for_goal([0.0, 0.0], 1.0),
    ];
    [cols[0].dot(g_ref), cols[1].dot(g_ref), cols[2].dot(g_ref)]
}

struct Cached {
    key: Vec<u64>,
    problem: MpcProblem,
    sol: MpcSolution,
    params: lcs::LcsParams,
}

/// The LCS-MPC policy of a learned model on a task: `solve` (warm-started from the shifted
/// previous solution, as in training and `lcsrl eval`), `act` (the first action, a failed
/// solve replaced by the previous plan's next action as in `lcsrl eval`), and the pure
/// functions of (Θ, x, goal) behind `lcsrl.jax.mpc_first_action`.
#[pyclass(name = "Mpc", module = "lcsrl")]
pub struct PyMpc {
    shared: Arc<Shared>,
    task: PyTask,
    policy: Mutex<MpcPolicy>,
    /// The last cold solve of `first_action` (its backward pass re-uses it).
    cache: Mutex<Option<Cached>>,
}

fn goal3(g: &Bound<'_, PyAny>) -> PyResult<Goal> {
    let v = vector(g, "goal", 3)?;
    Ok(Goal {
        pos: [v[0], v[1]],
        yaw: v[2],
    })
}

fn bits(parts: &[&[f64]]) -> Vec<u64> {
    parts
        .iter()
        .flat_map(|p| p.iter().map(|v| v.to_bits()))
        .collect()
}

impl PyMpc {
    fn lock_policy(&self) -> std::sync::MutexGuard<'_, MpcPolicy> {
        self.policy.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A cold solve at (Θ, x, goal), cached by the exact bits of its inputs.
    fn cold<'a>(
        &self,
        cache: &'a mut Option<Cached>,
        theta: &[f64],
        x: &[f64],
        goal: &[f64],
    ) -> PyResult<&'a Cached> {
        let key = bits(&[theta, x, goal]);
        if cache.as_ref().is_none_or(|c| c.key != key) {
            let mut params = self.shared.params.clone();
            params.set_theta(theta).map_err(crate::errors::lcs_err)?;
            let mut pol = self.shared.policy(&params)?;
            let g = Goal {
                pos: [goal[0], goal[1]],
                yaw: goal[2],
            };
            let sol = pol.solve(x, &g).map_err(mpc_err)?;
            *cache = Some(Cached {
                key,
                problem: pol.problem().clone(),
                sol,
                params,
            });
        }
        Ok(cache.as_ref().expect("filled"))
    }
}

/// Input bounds from None (the task's ±action_bound), a (lo, hi) pair, a dict with `lo` and
/// `hi`, or a JSON file such as a run's `policy.json`; with the planner's cost weights that
/// such a file holds beside its bounds (`plan_cost` of a run with `ppo.learn_cost`, what
/// `lcsrl eval` plans with), if any.
fn bounds_arg(
    obj: Option<&Bound<'_, PyAny>>,
    action_bound: f64,
) -> PyResult<(Bounds, Option<trifinger::CostWeights>)> {
    let Some(obj) = obj else {
        return Ok((Bounds::symmetric(NU, action_bound), None));
    };
    let mut plan_cost = None;
    let (lo, hi) = if let Ok(p) = obj.extract::<std::path::PathBuf>() {
        let text = std::fs::read_to_string(&p).map_err(|e| {
            pyo3::exceptions::PyOSError::new_err(format!("bounds: reading {}: {e}", p.display()))
        })?;
        let b = lcsrl::cmd::eval::parse_bounds(&text, &p.display().to_string())
            .map_err(crate::errors::anyhow_err)?;
        plan_cost = lcsrl::cmd::eval::read_plan_cost(&p).map_err(crate::errors::anyhow_err)?;
        (b.lo, b.hi)
    } else if let Ok(d) = obj.cast::<PyDict>() {
        let get = |k: &str| -> PyResult<Vec<f64>> {
            let v = d
                .get_item(k)?
                .ok_or_else(|| value_err(format!("bounds: no key {k:?}")))?;
            vector(&v, &format!("bounds[{k:?}]"), NU)
        };
        (get("lo")?, get("hi")?)
    } else {
        let (lo, hi): (Bound<'_, PyAny>, Bound<'_, PyAny>) = obj.extract().map_err(|_| {
            value_err("bounds: expected None, (lo, hi), {'lo': ..., 'hi': ...} or a JSON file")
        })?;
        (vector(&lo, "bounds lo", NU)?, vector(&hi, "bounds hi", NU)?)
    };
    if let Some(i) = (0..NU).find(|&i| lo[i] >= hi[i]) {
        return Err(value_err(format!(
            "bounds: lower {} is not below upper {} at component {i}",
            lo[i], hi[i]
        )));
    }
    Ok((Bounds { lo, hi }, plan_cost))
}

#[pymethods]
impl PyMpc {
    /// The LCS-MPC of `model` on `task` (its cost weights, eq. 13). Settings default to
    /// `[mpc]` of a run configuration (`horizon` 5, `epsilon` 1e-5, `solver` "native");
    /// `bounds` to the task's ±action_bound (a run's `policy.json` gives its trust region, and
    /// the cost weights it learned, `plan_cost`, when it holds them, as `lcsrl eval` plans).
    #[new]
    #[pyo3(signature = (model, task=None, *, horizon=None, epsilon=None, solver=None, bounds=None, native_mu_warm=None, native_warm=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &PyLcs,
        task: Option<&Bound<'_, PyAny>>,
        horizon: Option<usize>,
        epsilon: Option<f64>,
        solver: Option<String>,
        bounds: Option<&Bound<'_, PyAny>>,
        native_mu_warm: Option<f64>,
        native_warm: Option<String>,
    ) -> PyResult<Self> {
        let task = crate::task::task_or_cube(task)?;
        let dims = model.params.dims();
        if dims.nx != NX || dims.nu != NU {
            return Err(value_err(format!(
                "the TriFinger MPC needs a model with nx = {NX}, nu = {NU}; this one has nx = {}, nu = {}",
                dims.nx, dims.nu
            )));
        }
        let mut settings = MpcSettings::default();
        if let Some(h) = horizon {
            settings.horizon = h;
        }
        if let Some(e) = epsilon {
            settings.epsilon = e;
        }
        if let Some(s) = solver {
            settings.solver = s.parse().map_err(value_err)?;
        }
        if let Some(m) = native_mu_warm {
            settings.native.mu_init_warm = m;
        }
        if let Some(w) = native_warm {
            settings.native.warm_entry = match w.as_str() {
                "recentre" => mpc::WarmEntry::Recentre,
                "path" => mpc::WarmEntry::Path,
                other => {
                    return Err(value_err(format!(
                        "native_warm: unknown value {other:?} (known: recentre, path)"
                    )))
                }
            };
        }
        // The configuration's own ranges (`[mpc]`, docs/options.md), named by keyword.
        settings.check_ranges().map_err(|e| {
            // Named by keyword: `native_mu_warm` is `[mpc.native] mu_init_warm`.
            let msg = e.0.replace("mpc.native.mu_init_warm", "native_mu_warm");
            value_err(msg.trim_start_matches("mpc.").to_string())
        })?;
        let (bounds, plan_cost) = bounds_arg(bounds, task.task.action_bound)?;
        let weights = plan_cost.unwrap_or_else(|| task.task.cost.clone());
        let policy = MpcPolicy::new(model.params.to_lcs(), &weights, &settings, &bounds)
            .map_err(learn_err)?;
        Ok(Self {
            shared: Arc::new(Shared {
                params: model.params.clone(),
                weights,
                settings,
                bounds,
            }),
            task,
            policy: Mutex::new(policy),
            cache: Mutex::new(None),
        })
    }

    /// pickle and copy: the model, the task and what it plans with (settings, bounds, cost
    /// weights); a restored `Mpc` starts cold, as after `reset`, its failure count at zero.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (PyLcs, PyTask, String))> {
        let state = serde_json::json!({
            "settings": &self.shared.settings,
            "bounds": &self.shared.bounds,
            "weights": &self.shared.weights,
        });
        Ok((
            py.get_type::<PyMpc>().getattr("_restore")?,
            (self.model(), self.task.clone(), state.to_string()),
        ))
    }

    /// [`PyMpc::__reduce__`]'s inverse.
    #[staticmethod]
    fn _restore(model: &PyLcs, task: PyRef<'_, PyTask>, state: &str) -> PyResult<Self> {
        let task = task.clone();
        #[derive(serde::Deserialize)]
        struct State {
            settings: MpcSettings,
            bounds: Bounds,
            weights: CostWeights,
        }
        let s: State = serde_json::from_str(state)
            .map_err(|e| value_err(format!("Mpc: a malformed pickled state: {e}")))?;
        let policy = MpcPolicy::new(model.params.to_lcs(), &s.weights, &s.settings, &s.bounds)
            .map_err(learn_err)?;
        Ok(Self {
            shared: Arc::new(Shared {
                params: model.params.clone(),
                weights: s.weights,
                settings: s.settings,
                bounds: s.bounds,
            }),
            task,
            policy: Mutex::new(policy),
            cache: Mutex::new(None),
        })
    }

    /// The model planned with.
    #[getter]
    fn model(&self) -> PyLcs {
        PyLcs {
            params: self.shared.params.clone(),
        }
    }
    #[getter]
    fn task(&self) -> PyTask {
        self.task.clone()
    }
    #[getter]
    fn horizon(&self) -> usize {
        self.shared.settings.horizon
    }
    /// The settings as a dict (the keys of a run's `[mpc]`, `native_mu_warm` and `native_warm`
    /// for `[mpc.native]`'s `mu_init_warm` and `warm_entry`, as the keywords) with the `bounds`.
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("horizon", self.shared.settings.horizon)?;
        d.set_item("epsilon", self.shared.settings.epsilon)?;
        d.set_item("solver", self.shared.settings.solver.name())?;
        d.set_item("native_mu_warm", self.shared.settings.native.mu_init_warm)?;
        d.set_item(
            "native_warm",
            match self.shared.settings.native.warm_entry {
                mpc::WarmEntry::Recentre => "recentre",
                mpc::WarmEntry::Path => "path",
            },
        )?;
        d.set_item("bounds_lo", vec1(py, self.shared.bounds.lo.clone()))?;
        d.set_item("bounds_hi", vec1(py, self.shared.bounds.hi.clone()))?;
        Ok(d)
    }
    /// Failed solves replaced by a fallback action in `act` since construction.
    #[getter]
    fn failures(&self) -> usize {
        self.lock_policy().failures()
    }

    /// Forgets the warm start (call at the start of an episode).
    fn reset(&self) {
        self.lock_policy().reset();
    }

    /// Solves the MPC at state `x` (9,) for `goal` (x, y, yaw), warm-started from the shifted
    /// previous solution unless `warm=False` (or after `reset`). Raises `SolveError` when the
    /// solver does not converge, `ValueError` on wrong shapes or non-finite inputs.
    #[pyo3(signature = (x, goal, *, warm=true))]
    fn solve(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        warm: bool,
    ) -> PyResult<PySolution> {
        let xv = vector(x, "x", NX)?;
        let g = goal3(goal)?;
        let mut guard = self.lock_policy();
        let pol: &mut MpcPolicy = &mut guard;
        if !warm {
            pol.reset();
        }
        let sol = py.detach(|| pol.solve(&xv, &g)).map_err(mpc_err)?;
        Ok(PySolution {
            shared: Arc::clone(&self.shared),
            x0: xv,
            goal: g,
            sol,
        })
    }

    /// The action μ_Θ(x): the first action of a warm-started solve; a failed solve is counted
    /// (`failures`) and replaced by the previous plan's next action (or zero), as in
    /// `lcsrl eval`.
    fn act<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xv = vector(x, "x", NX)?;
        let g = goal3(goal)?;
        let mut guard = self.lock_policy();
        let pol: &mut MpcPolicy = &mut guard;
        let u = py.detach(|| pol.act(&xv, &g));
        Ok(vec1(py, u))
    }

    /// u₀*(Θ, x, goal) of a cold solve with the model's Θ replaced by `theta`: a pure
    /// function of its inputs (the forward pass of `lcsrl.jax.mpc_first_action`).
    fn first_action<'py>(
        &self,
        py: Python<'py>,
        theta: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let th = vector(theta, "theta", self.shared.params.n_params())?;
        let xv = vector(x, "x", NX)?;
        let gv = vector(goal, "goal", 3)?;
        let mut guard = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let cache: &mut Option<Cached> = &mut guard;
        let u = py.detach(|| -> PyResult<Vec<f64>> {
            Ok(self.cold(cache, &th, &xv, &gv)?.sol.u[0]
                .as_slice()
                .to_vec())
        })?;
        Ok(vec1(py, u))
    }

    /// (wᵀ du₀*/dΘ, wᵀ du₀*/dx, wᵀ du₀*/dgoal) at (Θ, x, goal), the backward pass of
    /// `lcsrl.jax.mpc_first_action` (re-uses the forward solve when the inputs are the same).
    fn first_action_vjp<'py>(
        &self,
        py: Python<'py>,
        theta: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
        w: &Bound<'py, PyAny>,
    ) -> PyResult<Vjp<'py>> {
        let th = vector(theta, "theta", self.shared.params.n_params())?;
        let xv = vector(x, "x", NX)?;
        let gv = vector(goal, "goal", 3)?;
        let w = DVector::from_vec(vector(w, "w", NU)?);
        let mut guard = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let cache: &mut Option<Cached> = &mut guard;
        let (gt, gx, gref) =
            py.detach(|| -> PyResult<(Vec<f64>, DVector<f64>, DVector<f64>)> {
                let c = self.cold(cache, &th, &xv, &gv)?;
                mpc::vjp_theta_x0(&c.problem, &c.sol, &c.params, &w).map_err(mpc_err)
            })?;
        Ok((
            vec1(py, gt),
            vec1(py, gx.as_slice().to_vec()),
            vec1(py, goal_grad(&gref).to_vec()),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Mpc(task={:?}, horizon={}, epsilon={:e}, solver={:?})",
            self.task.source,
            self.shared.settings.horizon,
            self.shared.settings.epsilon,
            self.shared.settings.solver.name()
        )
    }
}

impl PyMpc {
    /// Runs `f` on the policy (for the Rust side of the benchmarks).
    pub fn with_policy<T>(&self, f: impl FnOnce(&mut MpcPolicy) -> T) -> T {
        let mut guard = self.lock_policy();
        f(&mut guard)
    }
}
