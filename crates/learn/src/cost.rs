//! The TriFinger task's cost (paper eq. 13) as the LCS-MPC's generic quadratic cost
//! ([`mpc::QuadCost`]): the state layout x = [p_obj (2), α (1), p_tip1 (2), p_tip2 (2),
//! p_tip3 (2)], the reference x_ref for a goal, and the weight matrices Q, R, Q_f from the
//! task's [`trifinger::CostWeights`].

use mpc::QuadCost;
use nalgebra::{DMatrix, DVector};
use trifinger::CostWeights;

/// x_ref = [g, α_g, g, g, g] for x = [p_obj (2), α (1), p_tip1 (2), p_tip2 (2), p_tip3 (2)]:
/// with it, eq. 13 is exactly (x − x_ref)ᵀQ(x − x_ref) (tip − obj = (tip − g) − (obj − g)).
pub fn x_ref_for_goal(pos: [f64; 2], yaw: f64) -> DVector<f64> {
    let [gx, gy] = pos;
    DVector::from_vec(vec![gx, gy, yaw, gx, gy, gx, gy, gx, gy])
}

/// The state-weight matrix of w_to·Σ_i‖p_tip_i − p_obj‖² + w_op‖p_obj − g‖² + w_yaw(α − α_g)².
fn state_weights(w_to: f64, w_op: f64, w_yaw: f64) -> DMatrix<f64> {
    let mut q = DMatrix::zeros(9, 9);
    for axis in 0..2 {
        let obj = axis;
        q[(obj, obj)] += w_op;
        for tip in 0..3 {
            let t = 3 + 2 * tip + axis;
            // w_to (e_t − e_obj)(e_t − e_obj)ᵀ
            q[(t, t)] += w_to;
            q[(obj, obj)] += w_to;
            q[(t, obj)] -= w_to;
            q[(obj, t)] -= w_to;
        }
    }
    q[(2, 2)] = w_yaw;
    q
}

/// The cost of eq. 13 with the task's weights and reference (see [`x_ref_for_goal`]).
pub fn quad_cost(w: &CostWeights, x_ref: DVector<f64>) -> QuadCost {
    QuadCost {
        q: state_weights(w.tip_obj, w.obj_pos, w.obj_yaw),
        r: DMatrix::identity(6, 6) * w.u,
        q_f: state_weights(w.final_tip_obj, w.final_obj_pos, w.final_obj_yaw),
        x_ref,
    }
}

/// The cost of eq. 13 for a goal [x, y, yaw].
pub fn goal_cost(w: &CostWeights, goal: &[f64; 3]) -> QuadCost {
    quad_cost(w, x_ref_for_goal([goal[0], goal[1]], goal[2]))
}

/// One weight of eq. 13, by its key in a task's `[cost]` (and in `[mpc.plan_cost]`,
/// `ppo.learn_cost`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weight {
    TipObj,
    ObjPos,
    ObjYaw,
    U,
    FinalTipObj,
    FinalObjPos,
    FinalObjYaw,
}

impl Weight {
    /// Every weight, in the order of a task's `[cost]`.
    pub const ALL: [Weight; 7] = [
        Weight::TipObj,
        Weight::ObjPos,
        Weight::ObjYaw,
        Weight::U,
        Weight::FinalTipObj,
        Weight::FinalObjPos,
        Weight::FinalObjYaw,
    ];

    /// Its key.
    pub fn key(self) -> &'static str {
        WEIGHT_KEYS[Self::ALL.iter().position(|w| *w == self).expect("in ALL")]
    }
}

impl std::fmt::Display for Weight {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// The keys of a task's `[cost]` (and of `[mpc.plan_cost]`, `ppo.learn_cost`), in order.
pub const WEIGHT_KEYS: [&str; 7] = [
    "tip_obj",
    "obj_pos",
    "obj_yaw",
    "u",
    "final_tip_obj",
    "final_obj_pos",
    "final_obj_yaw",
];

/// The weight `key` of `w`.
pub fn weight_mut(w: &mut CostWeights, key: Weight) -> &mut f64 {
    match key {
        Weight::TipObj => &mut w.tip_obj,
        Weight::ObjPos => &mut w.obj_pos,
        Weight::ObjYaw => &mut w.obj_yaw,
        Weight::U => &mut w.u,
        Weight::FinalTipObj => &mut w.final_tip_obj,
        Weight::FinalObjPos => &mut w.final_obj_pos,
        Weight::FinalObjYaw => &mut w.final_obj_yaw,
    }
}

/// The weight `key` of `w`.
pub fn weight(w: &CostWeights, key: Weight) -> f64 {
    *weight_mut(&mut w.clone(), key)
}

/// dℓ/dw for each weight named in `keys`, from ℓ's gradients with respect to the cost's
/// matrices (`mpc::VjpParts::q`, `r`, `q_f`, along symmetric perturbations). Q, R and Q_f are
/// linear in the weights, so dℓ/dw = ⟨G_Q, Q(e_w)⟩ + ⟨G_R, R(e_w)⟩ + ⟨G_Qf, Q_f(e_w)⟩ with
/// e_w the weights that are 1 for `w` and 0 elsewhere.
pub fn weight_grads(parts: &mpc::sens::VjpParts, keys: &[Weight]) -> Vec<f64> {
    let zero = CostWeights {
        tip_obj: 0.0,
        obj_pos: 0.0,
        obj_yaw: 0.0,
        u: 0.0,
        final_tip_obj: 0.0,
        final_obj_pos: 0.0,
        final_obj_yaw: 0.0,
    };
    keys.iter()
        .map(|k| {
            let mut e = zero.clone();
            *weight_mut(&mut e, *k) = 1.0;
            let unit = quad_cost(&e, DVector::zeros(9));
            parts.q.dot(&unit.q) + parts.r.dot(&unit.r) + parts.q_f.dot(&unit.q_f)
        })
        .collect()
}
