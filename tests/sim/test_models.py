"""The robot MJCF files load identically in MuJoCo and Pinocchio and match sim.robots."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from sim.robots import ARM6, ARM7, MASTER, ROBOTS, SLAVE, RobotSpec

SPECS = list(ROBOTS.values())


def _load(spec: RobotSpec) -> tuple[mujoco.MjModel, mujoco.MjData, pin.Model]:
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf))
    return m, mujoco.MjData(m), pin.buildModelFromMJCF(str(spec.mjcf))


def _mj_mass(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray) -> np.ndarray:
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_mujoco_and_pinocchio_agree(spec: RobotSpec) -> None:
    m, d, pm = _load(spec)
    pd = pm.createData()
    assert m.nv == m.nq == pm.nv == pm.nq == len(spec.joints)
    np.testing.assert_allclose(m.body_mass.sum(), sum(i.mass for i in pm.inertias), rtol=1e-12)
    home = m.key(spec.home_key).qpos
    rng = np.random.default_rng(0)
    for q in [home, *(rng.uniform(-np.pi, np.pi, m.nv) for _ in range(5))]:
        np.testing.assert_allclose(_mj_mass(m, d, q), pin.crba(pm, pd, q), atol=1e-12)
        pin.framesForwardKinematics(pm, pd, q)
        oMf = pd.oMf[pm.getFrameId(spec.ee_site)]
        np.testing.assert_allclose(d.site(spec.ee_site).xpos, oMf.translation, atol=1e-12)
        np.testing.assert_allclose(
            d.site(spec.ee_site).xmat.reshape(3, 3), oMf.rotation, atol=1e-12
        )


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_model_rules_and_names(spec: RobotSpec) -> None:
    m, d, _ = _load(spec)
    assert m.opt.timestep == 0.001
    np.testing.assert_allclose(m.opt.gravity, [0.0, 0.0, -9.81])
    assert all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    assert not m.dof_armature.any() and not m.dof_damping.any() and not m.dof_frictionloss.any()
    assert [m.joint(i).name for i in range(m.njnt)] == list(spec.joints)
    assert [m.actuator(i).name for i in range(m.nu)] == list(spec.actuators)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 1.0)
    assert not m.actuator_ctrllimited.any()
    np.testing.assert_allclose(m.key(spec.home_key).qpos, spec.home_qpos, atol=1e-12)
    assert m.site(spec.ee_site) is not None
    assert np.all(m.body_mass[1:] > 0)  # every body has an explicit <inertial>
    mujoco.mj_resetDataKeyframe(m, d, m.key(spec.home_key).id)
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_home_is_well_conditioned(spec: RobotSpec) -> None:
    m, d, _ = _load(spec)
    mujoco.mj_resetDataKeyframe(m, d, m.key(spec.home_key).id)
    mujoco.mj_forward(m, d)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, m.site(spec.ee_site).id)
    J = np.vstack([jacp, jacr])[list(spec.task_axes)]
    assert np.linalg.svd(J, compute_uv=False).min() > 0.1


def test_home_positions() -> None:
    for spec, pos in ((MASTER, [0.215, 0.0, 0.0]), (SLAVE, [0.25 * np.sqrt(2.0), 0.0, 0.0])):
        m, d, _ = _load(spec)
        mujoco.mj_resetDataKeyframe(m, d, m.key(spec.home_key).id)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.site(spec.ee_site).xpos, pos, atol=1e-12)


def test_only_the_slave_tip_collides() -> None:
    m, _, _ = _load(SLAVE)
    colliding = [
        m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]
    ]
    assert colliding == [SLAVE.contact_geom]
    for spec in (MASTER, ARM6, ARM7):
        m, _, _ = _load(spec)
        assert not m.geom_contype.any() and not m.geom_conaffinity.any()


@pytest.mark.parametrize("spec", [SLAVE, MASTER], ids=lambda s: s.name)
def test_force_sensor_reads_minus_applied_force(spec: RobotSpec) -> None:
    """Hold the arm still under a known world force at the end effector: the force sensor reads
    minus that force (plus the tool's weight, +z) in the sensor-site frame."""
    assert spec.force_sensor and spec.torque_sensor and spec.sensor_site and spec.tool_body
    m, d, _ = _load(spec)
    assert m.sensor(spec.force_sensor).dim[0] == 3 and m.sensor(spec.torque_sensor).dim[0] == 3
    mujoco.mj_resetDataKeyframe(m, d, m.key(spec.home_key).id)
    mujoco.mj_forward(m, d)
    body = m.body(spec.tool_body).id
    f = np.array([1.0, -2.0, 0.5])
    p = d.site(spec.ee_site).xpos.copy()
    d.xfrc_applied[body, :3] = f  # world wrench at the body COM, equivalent to f at p
    d.xfrc_applied[body, 3:] = np.cross(p - d.xipos[body], f)
    tau_f = np.zeros(m.nv)
    mujoco.mj_applyFT(m, d, f, np.zeros(3), p, body, tau_f)
    d.ctrl[:] = d.qfrc_bias - tau_f  # static balance: qacc = 0
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, 0.0, atol=1e-9)
    R = d.site(spec.sensor_site).xmat.reshape(3, 3)
    weight = m.body_mass[body] * 9.81
    np.testing.assert_allclose(R @ d.sensor(spec.force_sensor).data, -f + [0, 0, weight], atol=1e-9)
