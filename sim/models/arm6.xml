<!--
  arm6: a UR5-like 6-DOF arm (benchmarks of controller cost vs DOF; not a calibrated UR5).
  Kinematic layout and rounded masses follow the public UR5 description (shoulder offset 0.138 m,
  upper arm 0.425 m, forearm 0.392 m, wrist offsets 0.127 / 0.100 / 0.100 m); inertias are
  uniform-cylinder estimates (ASSUMPTIONS).  Hinge joints only, armature 0, no damping or
  frictionloss, explicit <inertial> on every body, motors with gear 1 (ctrl = N m).
  End-effector site "ee" on the tool flange.  Gravity -z.
  Home keyframe: (-pi/2, -pi/2, pi/2, -pi/2, -pi/2, 0) is the usual UR "home", but its elbow is
  not singular and the wrist (q5 = -pi/2) is far from the q5 = 0 singularity.
-->
<mujoco model="arm6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" type="capsule" rgba="0.6 0.65 0.7 1"/>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.04" mass="4.0" diaginertia="0.00443 0.00443 0.0072"/>
      <body name="shoulder_link" pos="0 0 0.163">
        <joint name="shoulder_pan" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="3.7" diaginertia="0.0102675 0.0102675 0.00666"/>
        <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="0.7071068 0 0.7071068 0">
          <joint name="shoulder_lift" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0.2125" mass="8.393" diaginertia="0.133886 0.133886 0.0151074"/>
          <geom fromto="0 0 0 0 0 0.425" size="0.05"/>
          <body name="forearm_link" pos="0 -0.131 0.425">
            <joint name="elbow" type="hinge" axis="0 1 0"/>
            <inertial pos="0 0 0.196" mass="2.275" diaginertia="0.0311796 0.0311796 0.004095"/>
            <geom fromto="0 0 0 0 0 0.392" size="0.04"/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="0.7071068 0 0.7071068 0">
              <joint name="wrist_1" type="hinge" axis="0 1 0"/>
              <inertial pos="0 0.127 0" mass="1.219" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <geom fromto="0 0 0 0 0.127 0" size="0.035"/>
              <body name="wrist_2_link" pos="0 0.127 0">
                <joint name="wrist_2" type="hinge" axis="0 0 1"/>
                <inertial pos="0 0 0.1" mass="1.219" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <geom fromto="0 0 0 0 0 0.1" size="0.035"/>
                <body name="wrist_3_link" pos="0 0 0.1">
                  <joint name="wrist_3" type="hinge" axis="0 1 0"/>
                  <inertial pos="0 0.0771 0" mass="0.1889"
                            diaginertia="1.321e-4 9.89e-5 9.89e-5"/>
                  <geom fromto="0 0 0 0 0.1 0" size="0.03"/>
                  <site name="ee" pos="0 0.1 0" quat="0.7071068 -0.7071068 0 0" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_pan_motor" joint="shoulder_pan" gear="1"/>
    <motor name="shoulder_lift_motor" joint="shoulder_lift" gear="1"/>
    <motor name="elbow_motor" joint="elbow" gear="1"/>
    <motor name="wrist_1_motor" joint="wrist_1" gear="1"/>
    <motor name="wrist_2_motor" joint="wrist_2" gear="1"/>
    <motor name="wrist_3_motor" joint="wrist_3" gear="1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="-1.5707963 -1.5707963 1.5707963 -1.5707963 -1.5707963 0"/>
  </keyframe>
</mujoco>
