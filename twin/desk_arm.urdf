<?xml version="1.0"?>
<robot name="desktop-6dof-suction">
  <link name="base">
    <inertial><origin xyz="0.0 0.0 0.025" rpy="0 0 0"/><mass value="2.0"/><inertia ixx="0.0022166666666666667" ixy="0.0" ixz="0.0" iyy="0.0022166666666666667" iyz="0.0" izz="0.0036"/></inertial>
    <visual><origin xyz="0.0 0.0 0.025" rpy="0.0 -0.0 0.0"/><geometry><cylinder radius="0.06" length="0.05"/></geometry><material name="base_color"><color rgba="0.25 0.25 0.28 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.025" rpy="0.0 -0.0 0.0"/><geometry><cylinder radius="0.06" length="0.05"/></geometry></collision>
  </link>
  <link name="link1">
    <inertial><origin xyz="0.0 0.0 0.115" rpy="0 0 0"/><mass value="0.6"/><inertia ixx="0.022885" ixy="0.0" ixz="0.0" iyy="0.022885" iyz="0.0" izz="0.02048"/></inertial>
    <visual><origin xyz="0.0 0.0 0.115" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.04" length="0.15000000000000002"/></geometry><material name="link1_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.115" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.04" length="0.15000000000000002"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.039999999999999994" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.04"/></geometry><material name="link1_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.039999999999999994" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.04"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.19" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.04"/></geometry><material name="link1_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.19" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.0925 0.0 0.0" rpy="0 0 0"/><mass value="0.55"/><inertia ixx="0.0202475" ixy="0.0" ixz="0.0" iyy="0.021692395833333333" iyz="0.0" izz="0.021692395833333333"/></inertial>
    <visual><origin xyz="0.0925 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/><geometry><cylinder radius="0.03" length="0.125"/></geometry><material name="link2_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.0925 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/><geometry><cylinder radius="0.03" length="0.125"/></geometry></collision>
    <visual><origin xyz="0.03 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.03"/></geometry><material name="link2_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.03 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.03"/></geometry></collision>
    <visual><origin xyz="0.155 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.03"/></geometry><material name="link2_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.155 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.085 0.0 0.0" rpy="0 0 0"/><mass value="0.35"/><inertia ixx="0.012109375" ixy="0.0" ixz="0.0" iyy="0.012897604166666667" iyz="0.0" izz="0.012897604166666667"/></inertial>
    <visual><origin xyz="0.085 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/><geometry><cylinder radius="0.025" length="0.12000000000000001"/></geometry><material name="link3_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.085 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/><geometry><cylinder radius="0.025" length="0.12000000000000001"/></geometry></collision>
    <visual><origin xyz="0.025 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.025"/></geometry><material name="link3_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.025 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.025"/></geometry></collision>
    <visual><origin xyz="0.14500000000000002 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.025"/></geometry><material name="link3_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.14500000000000002 0.0 0.0" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <link name="link4">
    <inertial><origin xyz="0.0 0.0 0.0115" rpy="0 0 0"/><mass value="0.12"/><inertia ixx="0.00301981" ixy="0.0" ixz="0.0" iyy="0.00301981" iyz="0.0" izz="0.00302904"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0115" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.0115"/></geometry><material name="link4_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.0115" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.0115"/></geometry></collision>
  </link>
  <link name="link5">
    <inertial><origin xyz="0.0 0.0 0.0385" rpy="0 0 0"/><mass value="0.12"/><inertia ixx="0.00307381" ixy="0.0" ixz="0.0" iyy="0.00307381" iyz="0.0" izz="0.00302904"/></inertial>
    <visual><origin xyz="0.0 0.0 0.0385" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.022" length="0.033"/></geometry><material name="link5_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.0385" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.022" length="0.033"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.022" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.022"/></geometry><material name="link5_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.022" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.022"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.055" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.022"/></geometry><material name="link5_color"><color rgba="0.85 0.45 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.055" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.022"/></geometry></collision>
  </link>
  <link name="link6">
    <inertial><origin xyz="0.0 0.0 0.04275" rpy="0 0 0"/><mass value="0.08"/><inertia ixx="0.0020538550000000003" ixy="0.0" ixz="0.0" iyy="0.0020538550000000003" iyz="0.0" izz="0.00201024"/></inertial>
    <visual><origin xyz="0.0 0.0 0.035250000000000004" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.016" length="0.038500000000000006"/></geometry><material name="link6_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.035250000000000004" rpy="-0.0 -0.0 -1.5707963267948966"/><geometry><cylinder radius="0.016" length="0.038500000000000006"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.016" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.016"/></geometry><material name="link6_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.016" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.016"/></geometry></collision>
    <visual><origin xyz="0.0 0.0 0.05450000000000001" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.016"/></geometry><material name="link6_color"><color rgba="0.9 0.9 0.92 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 0.05450000000000001" rpy="0.0 -0.0 0.0"/><geometry><sphere radius="0.016"/></geometry></collision>
  </link>
  <link name="cup">
    <inertial><origin xyz="0.0 0.0 0.0" rpy="0 0 0"/><mass value="0.02"/><inertia ixx="1.095e-06" ixy="0.0" ixz="0.0" iyy="1.095e-06" iyz="0.0" izz="1.44e-06"/></inertial>
    <visual><origin xyz="0.0 0.0 -0.0075" rpy="0.0 -0.0 0.0"/><geometry><cylinder radius="0.012" length="0.015"/></geometry><material name="cup_color"><color rgba="0.1 0.1 0.1 1"/></material></visual>
    <collision><origin xyz="0.0 0.0 -0.0075" rpy="0.0 -0.0 0.0"/><geometry><cylinder radius="0.012" length="0.015"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-3.490658503988659" upper="3.490658503988659" effort="25.0" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.0 0.0 0.23" rpy="-1.5707963267948966 -1.5707963267948966 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="40.0" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.185 0.0 0.0" rpy="0.0 -0.0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="20.0" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.17 0.0 0.0" rpy="0.0 -0.0 1.5707963267948966"/><axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="2.6179938779914944" effort="3.0" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0.0 0.0 0.023" rpy="1.5707963267948966 -1.5707963267948966 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="2.6179938779914944" effort="3.0" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0.0 0.0 0.077" rpy="1.5707963267948966 -0.0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1.5" velocity="1.7453292519943295"/><dynamics damping="0" friction="0"/>
  </joint>
  <joint name="suction_point" type="fixed">
    <parent link="link6"/><child link="cup"/>
    <origin xyz="0.0 0.0 0.0855" rpy="0.0 -0.0 0.0"/>
  </joint>
</robot>
