//! The MuJoCo model, generated as an MJCF string from the task's primitives (no mesh files).
//!
//! Frames: world z up, table top at z = 0, arena centre at the origin. Finger i (i = 0, 1, 2)
//! sits at azimuth ψ_i = 120° i; its body frame has x = radial (outward) direction, y =
//! tangential, z up. Joints: upper about x (swings the finger sideways), middle about y (at
//! q = 0 the middle link hangs straight down; negative angles swing the knee outward),
//! lower about −y (negative angles bend the lower link back inward). At q0 = [0, −1, −1.5] the
//! knee points outward and the fingertip hangs 0.058 m outside the base at about 6 cm height.
//!
//! Collisions: table–object, table–fingertip, fingertip–object, link–object. Fingers do not
//! collide with each other (they cannot reach each other at the fingertip height held by the
//! OSC), links do not collide with the table.

use crate::task::{Part, Task};

/// Contact bits: table 1, object 2, fingertip 4, link 8.
const TABLE: (u32, u32) = (1, 2 | 4);
const OBJECT: (u32, u32) = (2, 1 | 4);
const TIP: (u32, u32) = (4, 1 | 2);
const LINK: (u32, u32) = (8, 2);

/// Azimuth of finger i (rad).
pub fn finger_azimuth(i: usize) -> f64 {
    i as f64 * 2.0 * std::f64::consts::PI / 3.0
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

/// MJCF of the task. `density` is the object's density (kg/m³); `crate::env` compiles once
/// at 1000 to measure the volume and then at the density that gives `object.mass`.
pub fn mjcf(task: &Task, density: f64) -> String {
    let r = &task.robot;
    let mut x = String::new();
    x += &format!(
        "<mujoco model=\"trifinger-{}\">\n\
         <compiler angle=\"radian\" autolimits=\"true\"/>\n\
         <option timestep=\"{}\" integrator=\"Euler\"/>\n\
         <size memory=\"2M\"/>\n",
        task.name, task.physics.timestep
    );
    let parts = task.object.shape.parts();
    let assets = mesh_assets(&parts);
    if !assets.is_empty() {
        x += &format!("<asset>\n{assets}</asset>\n");
    }
    x += "<worldbody>\n";
    x += &format!(
        "  <geom name=\"table\" type=\"plane\" size=\"0.5 0.5 0.01\" friction=\"{} 0.005 0.0001\" contype=\"{}\" conaffinity=\"{}\"/>\n",
        r.table_friction, TABLE.0, TABLE.1
    );
    x += &fingers(task);
    x += &object(task, &parts, density);
    x += "  </body>\n</worldbody>\n</mujoco>\n";
    x
}

/// The object's convex meshes as assets (empty when it has none).
fn mesh_assets(parts: &[Part]) -> String {
    let mut assets = String::new();
    for (k, p) in parts.iter().enumerate() {
        if let Part::Mesh { vertices } = p {
            let verts: Vec<String> = vertices.iter().map(|v| v3(*v)).collect();
            assets += &format!(
                "  <mesh name=\"object_part{k}\" vertex=\"{}\"/>\n",
                verts.join("  ")
            );
        }
    }
    assets
}

/// The three fingers' bodies (docs/reference.md §6).
fn fingers(task: &Task) -> String {
    let r = &task.robot;
    let mut x = String::new();
    let [l_mid, l_low] = r.link_lengths;
    let [m_up, m_mid, m_low] = r.link_masses;
    // The fingertip sphere carries a third of the lower link's mass.
    let (m_low_link, m_tip) = (m_low * 2.0 / 3.0, m_low / 3.0);
    let rg = &r.joint_ranges;
    for i in 0..3 {
        let psi = finger_azimuth(i);
        let base = [
            r.base_radius * psi.cos(),
            r.base_radius * psi.sin(),
            r.base_height,
        ];
        x += &format!(
            "  <body name=\"finger{i}_upper\" pos=\"{}\" euler=\"0 0 {psi}\">\n\
             \x20   <joint name=\"finger{i}_upper\" type=\"hinge\" axis=\"1 0 0\" range=\"{} {}\"/>\n\
             \x20   <geom type=\"capsule\" fromto=\"-0.02 0 0 0.02 0 0\" size=\"{}\" mass=\"{m_up}\" contype=\"0\" conaffinity=\"0\" rgba=\"0.5 0.5 0.5 1\"/>\n\
             \x20   <body name=\"finger{i}_middle\">\n\
             \x20     <joint name=\"finger{i}_middle\" type=\"hinge\" axis=\"0 1 0\" range=\"{} {}\"/>\n\
             \x20     <geom type=\"capsule\" fromto=\"0 0 0 0 0 {}\" size=\"{}\" mass=\"{m_mid}\" friction=\"{} 0.005 0.0001\" contype=\"{}\" conaffinity=\"{}\" rgba=\"0.6 0.6 0.6 1\"/>\n\
             \x20     <body name=\"finger{i}_lower\" pos=\"0 0 {}\">\n\
             \x20       <joint name=\"finger{i}_lower\" type=\"hinge\" axis=\"0 -1 0\" range=\"{} {}\"/>\n\
             \x20       <geom type=\"capsule\" fromto=\"0 0 0 0 0 {}\" size=\"{}\" mass=\"{m_low_link}\" friction=\"{} 0.005 0.0001\" contype=\"{}\" conaffinity=\"{}\" rgba=\"0.7 0.7 0.7 1\"/>\n\
             \x20       <geom name=\"tip{i}\" type=\"sphere\" pos=\"0 0 {}\" size=\"{}\" mass=\"{m_tip}\" friction=\"{} 0.005 0.0001\" contype=\"{}\" conaffinity=\"{}\" rgba=\"0.9 0.2 0.2 1\"/>\n\
             \x20       <site name=\"tip{i}\" pos=\"0 0 {}\" size=\"0.002\"/>\n\
             \x20     </body>\n\
             \x20   </body>\n\
             \x20 </body>\n",
            v3(base),
            rg[0][0],
            rg[0][1],
            r.link_radius,
            rg[1][0],
            rg[1][1],
            -l_mid,
            r.link_radius,
            task.object.friction,
            LINK.0,
            LINK.1,
            -l_mid,
            rg[2][0],
            rg[2][1],
            -(l_low - r.tip_radius),
            0.8 * r.link_radius,
            task.object.friction,
            LINK.0,
            LINK.1,
            -l_low,
            r.tip_radius,
            r.tip_friction,
            TIP.0,
            TIP.1,
            -l_low,
        );
    }
    x
}

/// The object's body: a free joint and one geom per convex part, at its resting height; the
/// body is closed by the caller.
fn object(task: &Task, parts: &[Part], density: f64) -> String {
    let mut x = String::new();
    let o = &task.object;
    x += &format!(
        "  <body name=\"object\" pos=\"0 0 {}\">\n    <freejoint name=\"object\"/>\n",
        o.shape.rest_height()
    );
    let common = format!(
        "density=\"{density}\" friction=\"{} 0.005 0.0001\" contype=\"{}\" conaffinity=\"{}\" rgba=\"0.2 0.4 0.9 1\"",
        o.friction, OBJECT.0, OBJECT.1
    );
    for (k, p) in parts.iter().enumerate() {
        x += &match p {
            Part::Box {
                half_extents,
                pos,
                quat,
            } => format!(
                "    <geom name=\"object_part{k}\" type=\"box\" size=\"{}\" pos=\"{}\" quat=\"{} {} {} {}\" {common}/>\n",
                v3(*half_extents),
                v3(*pos),
                quat[0],
                quat[1],
                quat[2],
                quat[3]
            ),
            Part::Cylinder {
                radius,
                half_height,
                pos,
                quat,
            } => format!(
                "    <geom name=\"object_part{k}\" type=\"cylinder\" size=\"{radius} {half_height}\" pos=\"{}\" quat=\"{} {} {} {}\" {common}/>\n",
                v3(*pos),
                quat[0],
                quat[1],
                quat[2],
                quat[3]
            ),
            Part::Sphere { radius, pos } => format!(
                "    <geom name=\"object_part{k}\" type=\"sphere\" size=\"{radius}\" pos=\"{}\" {common}/>\n",
                v3(*pos)
            ),
            Part::Mesh { .. } => format!(
                "    <geom name=\"object_part{k}\" type=\"mesh\" mesh=\"object_part{k}\" {common}/>\n"
            ),
        };
    }
    x
}
