<!--
  arm7: a Franka-Panda-like 7-DOF redundant arm (benchmarks of controller cost vs DOF; not a
  calibrated Panda).  Kinematic layout (0.333 / 0.316 / 0.0825 / 0.384 / 0.088 / 0.107 m) and link
  masses follow the public Panda description; COMs are rounded and inertias are diagonal
  uniform-body estimates (ASSUMPTIONS; the published link-1 inertia is known to be wrong).
  Hinge joints only (all about the local z axis), armature 0, no damping or frictionloss, explicit
  <inertial> on every body, motors with gear 1 (ctrl = N m).  End-effector site "ee" on the
  flange.  Gravity -z.
  Home keyframe: the Panda "ready" pose (0, 0, 0, -pi/2, 0, pi/2, pi/4), full rank 6.
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" type="capsule" rgba="0.9 0.9 0.9 1"/>
    <joint type="hinge" axis="0 0 1"/>
  </default>

  <worldbody>
    <body name="link0" pos="0 0 0">
      <inertial pos="-0.04 0 0.05" mass="2.9" diaginertia="0.0126 0.0148 0.0108"/>
      <body name="link1" pos="0 0 0.333">
        <joint name="joint1"/>
        <inertial pos="0 -0.03 -0.07" mass="4.97" diaginertia="0.0250 0.0230 0.0080"/>
        <geom fromto="0 0 -0.2 0 0 0" size="0.06"/>
        <body name="link2" quat="0.7071068 -0.7071068 0 0">
          <joint name="joint2"/>
          <inertial pos="0 -0.07 0.03" mass="0.646" diaginertia="0.0080 0.0030 0.0080"/>
          <geom fromto="0 0 0 0 -0.2 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0">
            <joint name="joint3"/>
            <inertial pos="0.04 0.02 -0.05" mass="3.229" diaginertia="0.0170 0.0160 0.0080"/>
            <geom fromto="0 0 -0.12 0 0 0" size="0.06"/>
            <body name="link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0">
              <joint name="joint4"/>
              <inertial pos="-0.04 0.05 0.02" mass="3.588" diaginertia="0.0170 0.0080 0.0160"/>
              <geom fromto="0 0 0 -0.0825 0.2 0" size="0.06"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0">
                <joint name="joint5"/>
                <inertial pos="0 0.04 -0.11" mass="1.226" diaginertia="0.0200 0.0180 0.0030"/>
                <geom fromto="0 0 -0.25 0 0 0" size="0.05"/>
                <body name="link6" quat="0.7071068 0.7071068 0 0">
                  <joint name="joint6"/>
                  <inertial pos="0.05 -0.01 0" mass="1.666" diaginertia="0.0020 0.0040 0.0050"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0">
                    <joint name="joint7"/>
                    <inertial pos="0 0 0.08" mass="0.735" diaginertia="0.0010 0.0010 0.0010"/>
                    <geom fromto="0 0 0 0 0 0.107" size="0.04"/>
                    <site name="ee" pos="0 0 0.107" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint1_motor" joint="joint1" gear="1"/>
    <motor name="joint2_motor" joint="joint2" gear="1"/>
    <motor name="joint3_motor" joint="joint3" gear="1"/>
    <motor name="joint4_motor" joint="joint4" gear="1"/>
    <motor name="joint5_motor" joint="joint5" gear="1"/>
    <motor name="joint6_motor" joint="joint6" gear="1"/>
    <motor name="joint7_motor" joint="joint7" gear="1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.5707963 0 1.5707963 0.7853982"/>
  </keyframe>
</mujoco>
