<!--
  Slave: a Quanser-like 2-DOF planar arm in the world x-y plane carrying a stapler tool.

  ASSUMPTIONS (no published values exist for the Quanser 2-DOF planar robot, see FACTS.md):
    link1: length 0.25 m, mass 0.80 kg, COM at 0.125 m, thin-rod inertia about the COM
           Izz = m L^2 / 12 = 4.1667e-3 kg m^2 (Ixx = 1.6e-4, Iyy = 4.1667e-3).
    link2: length 0.20 m, mass 0.50 kg, COM at 0.100 m, Izz = 1.6667e-3 kg m^2.
    tool:  stapler, 0.05 m long, mass 0.02 kg, COM at 0.025 m, Izz = 5e-6 kg m^2.
           The elbow-to-tip length is therefore 0.25 m (= link1).
  Both rotation axes are along world z; gravity is -z, perpendicular to the plane, so G(q) = 0 in
  joint space (a horizontal arm).

  Names used by the scene files (keep stable):
    joints "shoulder", "elbow"; actuators "shoulder_motor", "elbow_motor" (gear 1, ctrl = N m);
    body "tool" (jointless, welded to link2) and its jointless tip body "tip_body" (0.5 g) carrying
    site "ft_site" and site "tool_tip" at the tip (axes of the tool: x along the tool);
    geom "tip" (sphere r = 5 mm, the only geom that collides: contype = conaffinity = 1);
    sensors "tip_force", "tip_torque" on ft_site: the force/torque that the tool exerts on the tip
    body, in the ft_site frame = minus the contact wrench on the tip plus the tip body's own
    inertia/weight (0.5 g: negligible).
  Home keyframe: shoulder -pi/4, elbow +pi/2: tip at (0.3536, 0, 0) m, elbow bent 90 degrees.

  Rules for the controller-side Pinocchio model: explicit <inertial> on every body, hinge joints
  only, armature 0, no damping or frictionloss (plant friction is added by the simulator in code).
-->
<mujoco model="slave_planar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 0 1"/>
      <inertial pos="0.125 0 0" mass="0.80" diaginertia="1.6e-4 4.1667e-3 4.1667e-3"/>
      <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.02" contype="0" conaffinity="0"
            rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="0.25 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1"/>
        <inertial pos="0.10 0 0" mass="0.50" diaginertia="1e-4 1.6667e-3 1.6667e-3"/>
        <geom type="capsule" fromto="0 0 0 0.20 0 0" size="0.015" contype="0" conaffinity="0"
              rgba="0.2 0.6 0.9 1"/>
        <body name="tool" pos="0.20 0 0">
          <inertial pos="0.025 0 0" mass="0.02" diaginertia="1e-6 5e-6 5e-6"/>
          <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.004" contype="0" conaffinity="0"
                rgba="0.8 0.8 0.8 1"/>
        </body>
        <!-- The 6-axis F/T sensor sits at the tip (as on the paper's stapler): a light jointless
             sensing body, so the sensor reads the contact force, not the tool's inertia. -->
        <body name="tip_body" pos="0.25 0 0">
          <inertial pos="0 0 0" mass="0.0005" diaginertia="1e-9 1e-9 1e-9"/>
          <geom name="tip" type="sphere" pos="0 0 0" size="0.005" contype="1" conaffinity="1"
                rgba="0.9 0.2 0.2 1"/>
          <site name="ft_site" pos="0 0 0" size="0.006"/>
          <site name="tool_tip" pos="0 0 0" size="0.003"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1"/>
    <motor name="elbow_motor" joint="elbow" gear="1"/>
  </actuator>

  <sensor>
    <force name="tip_force" site="ft_site"/>
    <torque name="tip_torque" site="ft_site"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="-0.7853981633974483 1.5707963267948966"/>
  </keyframe>
</mujoco>
