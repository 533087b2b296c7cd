<?xml version="1.0"?>
<!-- The paper's planar two-link arm (section 4, eqs 41-44) with the values of
     config/canonical.toml [plant]: point masses at the link ends (m1 = 10 kg at
     the end of link 1, m20 = 2.5 kg at the end of link 2; the 2 kg payload is
     set on the model at the tip link, which is link 2's end), zero inertia
     about each centre of mass, links hanging along -z so that q = 0 is the arm
     hanging down and g(q) has sin q1 and sin(q1 + q2). The joints turn about x.
     damping/friction are canonical v1, v2 / C1, C2; the armature (J n^2) is not
     a URDF field: set it from the TOML (dynamics/tests/paper_arm.rs).
     Position limits and velocity are [plant_sim]'s, effort [safety] tau_max. -->
<robot name="paper_two_link">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" effort="400"/>
    <dynamics damping="4.0" friction="1.5"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 -1.0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <origin xyz="0 0 -1.0" rpy="0 0 0"/>
    <parent link="link1"/>
    <child link="link2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" effort="150"/>
    <dynamics damping="2.0" friction="0.8"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
    <parent link="link2"/>
    <child link="tip"/>
  </joint>
  <link name="tip"/>
</robot>
