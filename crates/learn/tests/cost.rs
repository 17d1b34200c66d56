//! The TriFinger cost (paper eq. 13) as a quadratic form in x − x_ref.

use learn::cost::{quad_cost, x_ref_for_goal};
use nalgebra::DVector;

#[test]
fn trifinger_quadratic_form_equals_eq_13() {
    let w = trifinger::CostWeights::default();
    let (goal, yaw) = ([0.03, -0.02], 0.4);
    let c = quad_cost(&w, x_ref_for_goal(goal, yaw));
    let x: DVector<f64> =
        DVector::from_vec(vec![0.01, 0.02, -0.1, 0.05, 0.0, -0.03, 0.04, -0.02, -0.05]);
    let u = DVector::from_vec(vec![0.01, -0.01, 0.005, 0.0, 0.002, -0.015]);
    let eq13 = |wt: f64, wp: f64, wy: f64| {
        let mut tips: f64 = 0.0;
        for i in 0..3 {
            tips += (x[3 + 2 * i] - x[0]).powi(2) + (x[4 + 2 * i] - x[1]).powi(2);
        }
        wt * tips
            + wp * ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2))
            + wy * (x[2] - yaw).powi(2)
    };
    let e = &x - &c.x_ref;
    let stage = e.dot(&(&c.q * &e)) + u.dot(&(&c.r * &u));
    let expect = eq13(w.tip_obj, w.obj_pos, w.obj_yaw) + w.u * u.norm_squared();
    assert!((stage - expect).abs() < 1e-12, "{stage} vs {expect}");
    let fin = e.dot(&(&c.q_f * &e));
    let expect_f = eq13(w.final_tip_obj, w.final_obj_pos, w.final_obj_yaw);
    assert!((fin - expect_f).abs() < 1e-12, "{fin} vs {expect_f}");
}
