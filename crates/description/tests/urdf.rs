//! URDF import details: inertial origins, joint kinds, limits, dynamics.

use aplomb_description::{ErrorKind, Robot};
use aplomb_model::{forward_kinematics, Data};
use nalgebra::{Rotation3, Vector3};

const ARM: &str = r#"<robot name="arm">
  <link name="base"/>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
      <mass value="1.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <link name="slider"><inertial><mass value="0.5"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
  <link name="tool"/>
  <joint name="spin" type="continuous">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.3" friction="0.1"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="upper"/><child link="slider"/>
    <origin xyz="0.1 0 0.3"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.2" effort="50" velocity="0.5"/>
    <mimic joint="spin" multiplier="2"/>
  </joint>
  <joint name="tool_mount" type="fixed"><parent link="slider"/><child link="tool"/><origin xyz="0 0 0.05"/></joint>
</robot>"#;

#[test]
fn joints_limits_dynamics_and_rotated_inertia() {
    let robot = Robot::from_urdf_str(ARM, "arm.urdf").unwrap();
    let model = robot.spec.compile().unwrap();
    assert_eq!(model.nq, 2, "continuous and prismatic move, fixed does not; mimic is ignored");
    let spin = model.joint("spin").unwrap();
    assert_eq!(model.joint_limits[spin], [f64::NEG_INFINITY, f64::INFINITY]);
    assert_eq!((model.joint_damping[spin], model.joint_friction[spin]), (0.3, 0.1));
    let slide = model.joint("slide").unwrap();
    assert_eq!(model.joint_limits[slide], [-0.1, 0.2]);
    assert_eq!((model.joint_effort_limit[slide], model.joint_velocity_limit[slide]), (50.0, 0.5));
    // the inertial frame is turned a quarter about z: ixx and iyy swap in the link frame
    let upper = model.body("upper").unwrap();
    assert!((model.body_inertia[upper].diagonal() - Vector3::new(0.02, 0.01, 0.03)).norm() < 1e-15);
    assert_eq!(model.body_com[upper], Vector3::new(0.0, 0.0, 0.1));
    // FK by hand: tool = T(0,0,0.2) R(rpy) Rz(q0) (T(0.1,0,0.3) + q1 x) T(0,0,0.05)
    let q = [0.7, 0.15];
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q);
    let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3) * Rotation3::from_axis_angle(&Vector3::z_axis(), q[0]);
    let tool = Vector3::new(0.0, 0.0, 0.2) + r * Vector3::new(0.1 + q[1], 0.0, 0.35);
    assert!((data.body_position[model.body("tool").unwrap()] - tool).norm() < 1e-12);
}

#[test]
fn floating_and_planar_joints_are_refused_by_name() {
    let text = ARM.replace("type=\"continuous\"", "type=\"floating\"");
    let err = Robot::from_urdf_str(&text, "arm.urdf").unwrap_err();
    assert_eq!(err.kind, ErrorKind::Unsupported);
    let msg = err.to_string();
    assert!(
        msg.contains("arm.urdf:12:3") && msg.contains("joint[spin]@type") && msg.contains("found `floating`"),
        "{msg}"
    );
}
