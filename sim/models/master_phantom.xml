<!--
  Master console: a PHANToM Premium 1.5A-like 3-DOF arm (simulated hardware).

  Published values (Cavusoglu, Feygin, Tendick, Presence 2002; see shared/FACTS.md):
    l1 = 0.215 m (upper arm, shoulder -> elbow), l2 = 0.170 m (forearm, elbow -> stylus tip),
    l5 = -0.0368 m, masses m_a 0.0202, m_c 0.0249, m_be 0.2359, m_df 0.1906 kg.

  SERIAL-CHAIN LUMPING (the real third joint is a parallelogram; this file is a serial chain):
    joint "yaw"      about world z (base turret),
    joint "shoulder" pitch, axis -y of the turret: q2 > 0 raises the upper arm,
    joint "elbow"    pitch, axis -y, RELATIVE to the upper arm; at q = 0 the forearm hangs
                     straight down.  The parallelogram's absolute angle is q3_par = q2 + q3.
    With that mapping the handle position relative to the shoulder is the published one:
      x = c1 (l1 c2 + l2 s3p), y = s1 (l1 c2 + l2 s3p), z = l1 s2 - l2 c3p,  s3p = sin(q2 + q3).
    Masses:
      upper_arm = m_a (thin rod, COM at l1/2) + m_df (block, COM at l5 = -0.0368 m, behind the
                  shoulder: the counterweight link d/f, parallel to link a) + m_be (block, COM ON the
                  shoulder axis).  Link b/e really turns with the absolute q3_par about the shoulder
                  with its COM l6 = 0.0527 m off the axis; a serial chain cannot couple it to q3, so its
                  mass is kept at the shoulder (this preserves its small inertia about the shoulder
                  and drops its gravity torque on q3).  Total 0.4467 kg, COM x = -0.01084 m,
                  inertia about the COM diag(2.8955e-4, 8.0541e-4, 8.0541e-4) kg m^2
                  (block radii of gyration 0.02 m for df, 0.03 m for be: ASSUMPTIONS).
      forearm   = m_c, thin rod of length l2 (COM at l2/2).
      turret    = 0.20 kg, 4e-4 kg m^2 (ASSUMPTION: not published).
      stylus    = 0.005 kg (ASSUMPTION), a jointless body carrying the handle site and the
                  handle force/torque sensor; Pinocchio merges it into the forearm.

  Placement: the shoulder axis is 0.170 m (= l2) above the world origin so that at the home
  keyframe (q = 0: upper arm horizontal along +x, forearm vertical) the handle sits at
  (0.215, 0, 0) m.  Gravity -z.  Task frame: world x, y, z.

  Rules for the controller-side Pinocchio model: explicit <inertial> on every body, hinge joints
  only, armature 0, no damping or frictionloss (plant friction is added by the simulator in code),
  motors with gear 1 and no ctrl limits (ctrl = joint torque, N m).
-->
<mujoco model="master_phantom">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <worldbody>
    <body name="turret" pos="0 0 0">
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0.085" mass="0.20" diaginertia="4e-4 4e-4 4e-4"/>
      <geom type="cylinder" fromto="0 0 0.02 0 0 0.15" size="0.03" contype="0" conaffinity="0"
            rgba="0.3 0.3 0.3 1"/>
      <body name="upper_arm" pos="0 0 0.170">
        <joint name="shoulder" type="hinge" axis="0 -1 0"/>
        <inertial pos="-0.01084079 0 0" mass="0.4467"
                  diaginertia="2.8955e-4 8.0541e-4 8.0541e-4"/>
        <geom type="capsule" fromto="0 0 0 0.215 0 0" size="0.006" contype="0" conaffinity="0"
              rgba="0.7 0.7 0.75 1"/>
        <geom type="box" pos="-0.0368 0 0" size="0.015 0.015 0.015" contype="0" conaffinity="0"
              rgba="0.2 0.2 0.2 1"/>
        <body name="forearm" pos="0.215 0 0">
          <joint name="elbow" type="hinge" axis="0 -1 0"/>
          <inertial pos="0 0 -0.085" mass="0.0249" diaginertia="5.997e-5 5.997e-5 1e-7"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.170" size="0.005" contype="0" conaffinity="0"
                rgba="0.7 0.7 0.75 1"/>
          <body name="stylus" pos="0 0 -0.170">
            <inertial pos="0 0 0" mass="0.005" diaginertia="1e-7 1e-7 1e-7"/>
            <geom type="sphere" size="0.008" contype="0" conaffinity="0" rgba="0.9 0.5 0.1 1"/>
            <site name="handle" pos="0 0 0" size="0.004"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="yaw_motor" joint="yaw" gear="1"/>
    <motor name="shoulder_motor" joint="shoulder" gear="1"/>
    <motor name="elbow_motor" joint="elbow" gear="1"/>
  </actuator>

  <sensor>
    <!-- Force/torque the forearm exerts on the stylus subtree, in the handle site frame:
         minus the wrench applied to the stylus (e.g. by a welded hand), plus stylus inertia. -->
    <force name="handle_force" site="handle"/>
    <torque name="handle_torque" site="handle"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0"/>
  </keyframe>
</mujoco>
