"""Robot constants: one block per robot model in ``sim/models/`` (mujoco_playground style).

Every name a scene file, the simulator or a controller needs (MJCF path, sites, joints, actuators,
sensors, home configuration, task axes) lives here, so the XML and the code agree in one place.
This module imports nothing heavy (no mujoco, no pinocchio).

Task axes index the 6-D spatial velocity ``[vx, vy, vz, wx, wy, wz]`` of the end-effector site,
expressed in the world frame (Pinocchio's ``LOCAL_WORLD_ALIGNED``), see ``common.dynamics``.
A MuJoCo site becomes a Pinocchio frame of the same name with the same placement.

Robots
------
MASTER (``master_phantom.xml``)
    PHANToM Premium 1.5A-like 3-DOF arm, modelled as a SERIAL chain: base yaw, shoulder pitch,
    elbow pitch relative to the upper arm (the real third joint is a parallelogram: its absolute
    angle is ``q3_par = q_shoulder + q_elbow``).  Published l1 = 0.215 m, l2 = 0.170 m and masses
    m_a, m_c, m_be, m_df (Cavusoglu et al. 2002) are lumped: upper arm = m_a + m_df (counterweight
    at l5 = -0.0368 m) + m_be (on the shoulder axis); forearm = m_c; turret 0.20 kg and stylus
    0.005 kg are assumptions.  See the XML header for inertias.  Home q = 0: upper arm horizontal,
    forearm vertical, handle at (0.215, 0, 0) m.  Task: world x, y, z.  The jointless body
    ``stylus`` carries the ``handle`` site (weld a hand body to body ``stylus`` or site
    ``handle``) and the sensors ``handle_force``/``handle_torque`` (handle-site frame, which turns
    with the forearm).
SLAVE (``slave_planar.xml``)
    Quanser-like 2-DOF planar arm in the x-y plane (ASSUMED values: links 0.25 m / 0.20 m + a
    0.05 m stapler tool, masses 0.80 / 0.50 / 0.02 kg).  Gravity is perpendicular to the plane, so
    G(q) = 0.  Body ``tool`` ends in the 0.5 g jointless ``tip_body`` carrying site ``ft_site`` (the tip, sensors ``tip_force``
    and ``tip_torque`` in its frame: minus the wrench applied to the tip), site ``tool_tip`` and
    the only colliding geom ``tip`` (contype = conaffinity = 1).  Home: shoulder -pi/4, elbow
    +pi/2, tip at (0.3536, 0, 0) m.  Task: world x, y.
ARM6 / ARM7 (``arm6.xml``, ``arm7.xml``)
    UR5-like and Panda-like arms for benchmarks of controller cost against DOF; site ``ee``; full
    6-D task (angular rows use the rotation vector, first-order valid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

MODELS_DIR: Path = Path(__file__).parent / "models"


@dataclass(frozen=True)
class RobotSpec:
    """Names and constants of one robot model.

    Attributes:
        name: model name (the MJCF ``<mujoco model=...>``).
        mjcf: path of the standalone MJCF file.
        ee_site: end-effector site (also a Pinocchio frame of that name).
        joints: hinge joint names, in qpos order.
        actuators: motor names, in ctrl order (gear 1: ctrl is joint torque, N m).
        home_qpos: joint positions of the ``home`` keyframe, rad.
        task_axes: rows of the 6-D world-aligned spatial velocity used as task space.
        force_sensor: MuJoCo force sensor name (3 values, N, sensor-site frame), or None.
        torque_sensor: MuJoCo torque sensor name (3 values, N m, sensor-site frame), or None.
        sensor_site: site the force/torque sensors are attached to, or None.
        tool_body: jointless body carrying the end-effector (and the sensor site), or None.
        contact_geom: the one geom meant to touch the environment, or None.
        home_key: name of the home keyframe.
    """

    name: str
    mjcf: Path
    ee_site: str
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    home_qpos: tuple[float, ...]
    task_axes: tuple[int, ...]
    force_sensor: str | None = None
    torque_sensor: str | None = None
    sensor_site: str | None = None
    tool_body: str | None = None
    contact_geom: str | None = None
    home_key: str = "home"

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def k(self) -> int:
        """Number of task dimensions."""
        return len(self.task_axes)


MASTER = RobotSpec(
    name="master_phantom",
    mjcf=MODELS_DIR / "master_phantom.xml",
    ee_site="handle",
    joints=("yaw", "shoulder", "elbow"),
    actuators=("yaw_motor", "shoulder_motor", "elbow_motor"),
    home_qpos=(0.0, 0.0, 0.0),
    task_axes=(0, 1, 2),
    force_sensor="handle_force",
    torque_sensor="handle_torque",
    sensor_site="handle",
    tool_body="stylus",
)

SLAVE = RobotSpec(
    name="slave_planar",
    mjcf=MODELS_DIR / "slave_planar.xml",
    ee_site="tool_tip",
    joints=("shoulder", "elbow"),
    actuators=("shoulder_motor", "elbow_motor"),
    home_qpos=(-math.pi / 4, math.pi / 2),
    task_axes=(0, 1),
    force_sensor="tip_force",
    torque_sensor="tip_torque",
    sensor_site="ft_site",
    tool_body="tip_body",
    contact_geom="tip",
)

ARM6 = RobotSpec(
    name="arm6",
    mjcf=MODELS_DIR / "arm6.xml",
    ee_site="ee",
    joints=("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"),
    actuators=(
        "shoulder_pan_motor",
        "shoulder_lift_motor",
        "elbow_motor",
        "wrist_1_motor",
        "wrist_2_motor",
        "wrist_3_motor",
    ),
    home_qpos=(-1.5707963, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0),
    task_axes=(0, 1, 2, 3, 4, 5),
)

ARM7 = RobotSpec(
    name="arm7",
    mjcf=MODELS_DIR / "arm7.xml",
    ee_site="ee",
    joints=tuple(f"joint{i}" for i in range(1, 8)),
    actuators=tuple(f"joint{i}_motor" for i in range(1, 8)),
    home_qpos=(0.0, 0.0, 0.0, -1.5707963, 0.0, 1.5707963, 0.7853982),
    task_axes=(0, 1, 2, 3, 4, 5),
)

ROBOTS: dict[str, RobotSpec] = {r.name: r for r in (MASTER, SLAVE, ARM6, ARM7)}
"""Every robot by model name."""
