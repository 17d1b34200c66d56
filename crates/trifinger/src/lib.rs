//! TriFinger moving an object, simulated in MuJoCo (SPEC §6, paper §V).

pub use mujoco_rs;

#[cfg(test)]
mod link_tests {
    use mujoco_rs::prelude::*;

    #[test]
    fn mujoco_loads_and_steps_a_falling_sphere() {
        let xml = r#"<mujoco><worldbody><body pos="0 0 1"><freejoint/>
            <geom type="sphere" size="0.1"/></body></worldbody></mujoco>"#;
        let model = MjModel::from_xml_string(xml).expect("model");
        let mut data = MjData::new(&model);
        for _ in 0..100 {
            data.step();
        }
        // Free fall for 100 default steps of 2 ms: z = 1 - g t^2 / 2 (semi-implicit Euler).
        let z = data.qpos()[2];
        assert!((z - (1.0 - 0.5 * 9.81 * 0.2f64.powi(2))).abs() < 0.01, "z = {z}");
    }
}
