"""The adaptation's projection box contains the true plant parameters, for every scenario and both
plant profiles (issue 12 part 2).

Adaptation.law = "robust" projects beta_hat onto a box around beta_hat(0). The projection keeps
V of Eq. (19) non-increasing only if the true parameters beta lie in the box (the projected
gradient never moves beta_hat away from a point of the box), so the box must contain the truth of
every plant the controllers are run on.

What "true parameters" are, read from the simulated plant, not from the controller:
- ideal profile: the plant is the MJCF the controllers load plus viscous + Coulomb friction of the
  regressor's own form, so beta = RobotDynamics.parameters(fv, fc) of the plant's friction levels.
  The test checks that Y(q, q', q'', q') beta reproduces the torques of the device's own MuJoCo
  model (mj_fullM, qfrc_bias, the plant's friction) to 1e-9, then that beta is in the box. (The
  ideal master's hand, welded to the stylus beyond the grip sensor that measures f_sur, has its
  mass zeroed there: it is not the robot.)
- lab profile: the plant's bodies are the nominal ones edited (link lengths 1 mm off, CoM shifts,
  reshaped inertias: sim.lab.perturb_spec, the same draws as the scenario's plant) plus armature
  and Stribeck friction. The inertial truth is the edited robot's own parameters (its MJCF read by
  Pinocchio, in its own joint frames), with joint 1's armature added to body 1's inertia about
  that joint's axis (z on both robots), where the basis can hold it; the test checks these
  reproduce the plant's MuJoCo torques with the armature of the other joints removed. That
  armature (M_jj += I_a, j >= 2, no change to the off-diagonal terms) and the 1 mm link error are
  not expressible in the controllers' regressor at all: they are unstructured error for the robust
  term, not parameters a box could hold. The Stribeck law's truth is its viscous b with any
  Coulomb level from the kinetic F_c to the break-away F_s, and its least-squares projections on
  the regressor's (q', tanh(q' / v_eps)) columns over |q'| <= 1 and 3 rad/s (below ~0.3 rad/s the
  projection's viscous term turns negative, the Stribeck dip; not asserted).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import mujoco
import numpy as np
import pytest

from common.dynamics import V_EPS_RAD_S, RobotDynamics
from sim.lab import perturb_spec, stribeck
from sim.robots import MASTER, SLAVE
from sim.scenario import (
    MASTER_BODIES,
    MASTER_LINKS,
    SCENARIOS,
    SLAVE_BODIES,
    SLAVE_LINKS,
    build_station,
    load_config,
    master_device,
    slave_device,
)

ROLES = {"console": (MASTER, master_device), "slave": (SLAVE, slave_device)}
LAB_ONLY = {"trocar"}  # its trocar is part of the lab slave (sim.trocar)
CASES = [
    (s, p, r)
    for s in SCENARIOS
    for p in ("ideal", "lab")
    for r in ROLES
    if not (p == "ideal" and s in LAB_ONLY)
]


def _setup(scenario: str, profile: str, role: str):
    cfg = load_config(scenario, [f"plant.profile={profile}"])
    spec, make = ROLES[role]
    device = make(cfg)
    station = build_station(role, cfg, device)
    plant = getattr(device, "plant", device)  # the lab driver's plant, or the ideal device
    model = plant.model
    if role == "console":  # the hand is not part of the robot (f_sur is measured at the grip)
        model.body_mass[plant.hand_id] = 0.0
        model.body_inertia[plant.hand_id] = 0.0
    side = cfg.master if role == "console" else cfg.slave
    if profile == "ideal":
        fv, fc = side.plant.friction_viscous, side.plant.friction_coulomb
        v_eps = 1e-3  # sim.plant.V_EPS, the regressor's own V_EPS_RAD_S

        def friction(v):
            return fv * v + fc * np.tanh(v / v_eps)
    else:
        law = (cfg.plant.master if role == "console" else cfg.plant.slave).friction

        def friction(v):
            return np.array([stribeck(x, law) for x in v.tolist()])

    return cfg, spec, station, model, friction


def _plant_torque(model, n, q, v, a, friction):
    """M(q) q'' + C(q, q') q' + G(q) + F(q') of the plant's robot joints, from MuJoCo."""
    d = mujoco.MjData(model)
    d.qpos[:n], d.qvel[:n] = q, v
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    return M[:n, :n] @ a + d.qfrc_bias[:n] + friction(v)


def _samples(spec, dyn, model, friction, v_max, count=300, seed=0):
    rng = np.random.default_rng(seed)
    Y, tau = [], []
    for _ in range(count):
        q = np.array(spec.home_qpos) + rng.uniform(-0.3, 0.3, dyn.n)
        v = rng.uniform(-v_max, v_max, dyn.n)
        a = rng.uniform(-20.0, 20.0, dyn.n)
        Y.append(dyn.regressor(q, v, a, v))  # Eq. (7) with psi1 = q'', psi2 = q'
        tau.append(_plant_torque(model, dyn.n, q, v, a, friction))
    return np.vstack(Y), np.concatenate(tau)


@pytest.mark.parametrize(("scenario", "profile", "role"), CASES)
def test_the_projection_box_contains_the_plants_true_parameters(scenario, profile, role):
    cfg, spec, station, model, friction = _setup(scenario, profile, role)
    dyn, ctrl = station.dyn, station.braic
    lo, hi = ctrl.projection_box
    if profile == "ideal":
        side = cfg.master if role == "console" else cfg.slave
        beta = dyn.parameters(fv=side.plant.friction_viscous, fc=side.plant.friction_coulomb)
        Y, tau = _samples(spec, dyn, model, friction, v_max=1.0, count=50)
        assert np.linalg.norm(Y @ beta - tau) <= 1e-9 * np.linalg.norm(tau)  # it is the truth
        outside = np.flatnonzero((beta < lo) | (beta > hi))
        assert outside.size == 0, (outside, beta[outside], lo[outside], hi[outside])
        return
    beta = _lab_inertial_truth(cfg, role, spec, model)
    nb = 10 * dyn.n_bodies
    outside = np.flatnonzero((beta < lo[:nb]) | (beta > hi[:nb]))
    assert outside.size == 0, (outside, beta[outside], lo[outside], hi[outside])


def _lab_inertial_truth(cfg, role, spec, model):
    """The lab plant robot's inertial parameters (10 per body), checked against its MuJoCo model."""
    lab = cfg.plant.master if role == "console" else cfg.plant.slave
    links, bodies, stream = (
        (MASTER_LINKS, MASTER_BODIES, 9) if role == "console" else (SLAVE_LINKS, SLAVE_BODIES, 10)
    )
    robot = mujoco.MjSpec.from_file(str(spec.mjcf))
    perturb_spec(robot, lab.model_error, np.random.default_rng([cfg.seed, stream]), links, bodies)
    n = len(spec.joints)
    compiled = robot.compile()
    nbody = compiled.nbody
    np.testing.assert_array_equal(compiled.body_mass, model.body_mass[:nbody])  # the same bodies
    np.testing.assert_array_equal(compiled.body_ipos, model.body_ipos[:nbody])
    np.testing.assert_array_equal(compiled.body_pos, model.body_pos[:nbody])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plant.xml"
        path.write_text(robot.to_xml())
        plant_dyn = RobotDynamics.from_mjcf(path, spec.ee_site, spec.task_axes, damping=0.05)
    beta = plant_dyn.parameters()[: 10 * plant_dyn.n_bodies]
    armature = model.dof_armature[:n].copy()
    assert np.all(armature > 0) and model.jnt_axis[0].tolist() == [0.0, 0.0, 1.0]
    beta[9] += armature[0]  # Izz of body 1 about joint 1's axis
    model.dof_armature[1:n] = 0.0  # what the basis cannot hold; removed for the check only
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = np.array(spec.home_qpos) + rng.uniform(-0.3, 0.3, n)
        v, a = rng.uniform(-1, 1, n), rng.uniform(-20, 20, n)
        tau = _plant_torque(model, n, q, v, a, lambda v: 0.0)
        Y = plant_dyn.regressor(q, v, a, v)[:, : beta.size]
        # to the XML round trip's printed precision (~1e-6); the armature of joint 1 is 2-25 % of tau
        np.testing.assert_allclose(Y @ beta, tau, rtol=1e-5, atol=1e-5 * np.abs(tau).max())
    model.dof_armature[1:n] = armature[1:]
    return beta


@pytest.mark.parametrize("role", ROLES)
def test_the_box_holds_the_lab_stribeck_levels(role):
    """Viscous b with a Coulomb level anywhere from the kinetic F_c to the break-away F_s."""
    cfg, _, station, _, _ = _setup("table1", "lab", role)
    law = (cfg.plant.master if role == "console" else cfg.plant.slave).friction
    n = station.dyn.n
    lo, hi = station.braic.projection_box
    fv_lo, fv_hi, fc_lo, fc_hi = lo[-2 * n : -n], hi[-2 * n : -n], lo[-n:], hi[-n:]
    assert np.all((fv_lo <= law.viscous) & (law.viscous <= fv_hi))
    for level in (law.coulomb, law.static):
        assert np.all((fc_lo <= level) & (level <= fc_hi)), (level, fc_lo, fc_hi)
    for v_max in (1.0, 3.0):
        v = np.linspace(-v_max, v_max, 20001)
        A = np.stack([v, np.tanh(v / V_EPS_RAD_S)], axis=1)
        (fv, fc), *_ = np.linalg.lstsq(A, [stribeck(x, law) for x in v.tolist()], rcond=None)
        assert np.all((fv_lo <= fv) & (fv <= fv_hi) & (fc_lo <= fc) & (fc <= fc_hi)), (fv, fc)
    # and the plant really applies that law (not the regressor's form)
    assert stribeck(1e-2, law) > law.coulomb + law.viscous * 1e-2
