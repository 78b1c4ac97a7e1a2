"""Golden BRAIC steps: one control period of each role written out plainly in NumPy.

The reference computes the paper's Cartesian laws (12) (master) and (13) (slave) from Pinocchio's
joint-space M, C, G (``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``
on a model whose inertias ARE beta_hat), the friction F(q') = fv q' + fc tanh(q' / v_eps), the frame
Jacobian J and a central finite difference of J along q' for J', mapped to task space by Eq. (6):

    M_x = J^-T M J^-1    C_x = J^-T (C - M J^-1 J') J^-1    G_x = J^-T G    F_x = J^-T F
    f   = -eta3 M_x eps + M_x x_ref'' + C_x x_ref' + G_x + F_x  -/+  f_meas  - mu_hat tanh(s eps)
    tau = J^T f                                                                  (Eq. 6: f = J^-T tau)

with the sliding surface (10) and reference velocity (11). The measured force enters as -f_sur on
the master (12, 14) and +f_env on the slave (13, 15): Eq. (3) has +f_sur (the surgeon's force on the
handle) on its right side and Eq. (4) -f_env (f_env: the force the tool applies to the tissue), so
each law cancels the force its robot feels. common.braic computes the same torque the other way,
through the regressor of Eq. (7) with psi1, psi2 of Eq. (16) (Eq. 14-15), so the two agree only if
the regressor, the kinematics and the signs are all right.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from common import braic as braic_module
from common.braic import Braic, BraicState
from common.config import PRESETS, Gains
from common.devices import Reading
from common.dynamics import V_EPS_RAD_S, RobotDynamics
from common.impedance import ImpedanceOutput
from console.station import ConsoleStation
from sim.robots import ARM6, MASTER, SLAVE
from slave_station.station import SlaveStation

ROLES = {"master": MASTER, "slave": SLAVE}
FV, FC = (0.004, 0.003), (0.01, 0.02)  # beta_hat's friction estimate (viscous, Coulomb)


def _hat_model(spec, scale: np.ndarray) -> pin.Model:
    """The robot's Pinocchio model with each body's inertia scaled (beta_hat != the nominal)."""
    model = pin.buildModelFromMJCF(str(spec.mjcf))
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    for j in range(1, model.njoints):
        body = model.inertias[j]
        s = scale[j - 1]
        model.inertias[j] = pin.Inertia(s * body.mass, body.lever, s * body.inertia)
    return model


def _beta_of(model: pin.Model, fv, fc) -> np.ndarray:
    inertial = [model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)]
    return np.concatenate([*inertial, fv, fc])


def golden_step(model, frame, rows, q, v, ref, x_int, f_meas, role, gains, mu, fv, fc, dt):
    """Eqs. (10), (11), (12)/(13), (6) in plain NumPy; returns (tau, eps, new int x~)."""
    data = model.createData()
    fid = model.getFrameId(frame)

    def jac(qq):
        return pin.computeFrameJacobian(model, data, qq, fid, pin.LOCAL_WORLD_ALIGNED)[rows]

    pin.framesForwardKinematics(model, data, q)
    x = data.oMf[fid].translation[rows].copy()
    J = jac(q)
    h = 1e-6
    J_dot = (jac(q + h * v) - jac(q - h * v)) / (2 * h)  # dJ/dt = sum_i dJ/dq_i q'_i
    x_dot = J @ v
    e1, e2, e3 = gains.eta1, gains.eta2, gains.eta3
    xt, xt_dot = x - ref.x, x_dot - ref.v
    x_int = x_int + xt * dt
    eps = xt_dot + e1 * xt + e2 * x_int  # (10)
    xr_dot = ref.v - e1 * xt - e2 * x_int  # (11)
    xr_ddot = ref.a - e1 * xt_dot - e2 * xt  # d/dt (11)
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(model, data, q, v)
    G = pin.computeGeneralizedGravity(model, data, q)
    F = np.asarray(fv) * v + np.asarray(fc) * np.tanh(v / V_EPS_RAD_S)
    Ji = np.linalg.inv(J)
    M_x = Ji.T @ M @ Ji  # (6)
    C_x = Ji.T @ (C - M @ Ji @ J_dot) @ Ji
    G_x, F_x = Ji.T @ G, Ji.T @ F
    slope = gains.tanh_slope
    if gains.robust_gain_max is not None:
        slope = min(slope, gains.robust_gain_max / mu)
    force_term = -f_meas if role == "master" else f_meas  # -f_sur (12), +f_env (13)
    f = -e3 * M_x @ eps + M_x @ xr_ddot + C_x @ xr_dot + G_x + F_x + force_term
    f = f - mu * np.tanh(slope * eps)
    return J.T @ f, eps, x_int


def _state(rng, spec, n, k, x0):
    q = np.array(spec.home_qpos) + rng.uniform(-0.3, 0.3, n)
    v = rng.uniform(-1.0, 1.0, n)
    ref = ImpedanceOutput(
        x=x0 + rng.uniform(-0.005, 0.005, k), v=rng.uniform(-0.05, 0.05, k), a=rng.uniform(-1, 1, k)
    )
    return q, v, ref, rng.uniform(-1e-4, 1e-4, k), rng.uniform(-2.0, 2.0, k)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("role", ROLES)
def test_one_braic_step_is_eqs_12_13_written_out(role, seed):
    """Random state, reference, integral, force, mu_hat and a beta_hat 30 % off the nominal."""
    spec = ROLES[role]
    rng = np.random.default_rng([seed, 12])
    dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
    n, k = dyn.n, dyn.k
    fv, fc = np.array(FV[:1] * n), np.array(FC[1:] * n)
    hat = _hat_model(spec, 1.0 + rng.uniform(-0.3, 0.3, n))
    beta_hat = _beta_of(hat, fv, fc)
    gains = getattr(PRESETS["table1"], role).gains
    mu = float(rng.uniform(0.05, 2.0))  # above 0.1 N the slope is capped by robust_gain_max
    ctrl = Braic(dyn, gains, 1e-3, role)
    ctrl.initial_state(beta_hat)
    q, v, ref, x_int, f = _state(rng, spec, n, k, dyn.task_position(spec.home_qpos))
    st = BraicState(x_int=x_int, beta_hat=beta_hat, mu_hat=mu)
    new, out = ctrl.step(st, q, v, ref, f)
    tau, eps, x_int_new = golden_step(
        hat, spec.ee_site, list(spec.task_axes), q, v, ref, x_int, f, role, gains, mu, fv, fc, 1e-3
    )
    scale = np.max(np.abs(tau))
    assert scale > 1e-3  # not a trivially small torque
    np.testing.assert_allclose(out.tau, tau, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(out.eps, eps, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.x_int, x_int_new, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("role", ROLES)
def test_the_force_term_has_the_papers_sign(role):
    """Only f_meas changes: tau changes by -J^T df on the master (Eq. 14), +J^T df on the slave
    (Eq. 15), with J from Pinocchio directly."""
    spec = ROLES[role]
    dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
    ctrl = Braic(dyn, Gains(), 1e-3, role)
    st = ctrl.initial_state(dyn.parameters())
    q = np.array(spec.home_qpos) + 0.1
    v = np.full(dyn.n, 0.2)
    ref = ImpedanceOutput(x=dyn.task_position(q), v=np.zeros(dyn.k), a=np.zeros(dyn.k))
    df = np.arange(1.0, dyn.k + 1.0)
    _, a = ctrl.step(st, q, v, ref, np.zeros(dyn.k))
    _, b = ctrl.step(st, q, v, ref, df)
    model = pin.buildModelFromMJCF(str(spec.mjcf))
    J = pin.computeFrameJacobian(
        model, model.createData(), q, model.getFrameId(spec.ee_site), pin.LOCAL_WORLD_ALIGNED
    )[list(spec.task_axes)]
    sign = -1.0 if role == "master" else 1.0
    np.testing.assert_allclose(b.tau - a.tau, sign * J.T @ df, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("spec", [MASTER, SLAVE, ARM6], ids=lambda s: s.name)
def test_float_path_and_array_path_of_the_step_agree(spec, monkeypatch):
    """common.braic keeps J, J^-1, J' as rows of Python floats when k n <= _ROWS_MAX (the 2- and
    3-DOF arms) and as arrays above; both must give the same step (outputs and new state) to
    round-off. Each arm runs both paths: _ROWS_MAX set to 0 (arrays for all) and to 100 (floats
    for all, including the 6-DOF arm's generic row loops)."""
    dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
    gains = PRESETS["table1"].slave.gains
    rng = np.random.default_rng(7)
    beta = dyn.with_parameter_error(rng, 0.3, fv=0.01, fc=0.02)
    results = []
    for rows_max in (0, 100):
        monkeypatch.setattr(braic_module, "_ROWS_MAX", rows_max)
        ctrl = Braic(dyn, gains, 1e-3, "slave")
        assert ctrl._rows is (rows_max > 0)
        st = ctrl.initial_state(beta)
        r = np.random.default_rng(3)
        steps = []
        for _ in range(5):
            q = np.array(spec.home_qpos) + r.uniform(-0.2, 0.2, dyn.n)
            v = r.uniform(-0.5, 0.5, dyn.n)
            x0 = dyn.task_position(q)
            ref = ImpedanceOutput(
                x=x0 + r.uniform(-0.003, 0.003, dyn.k),
                v=r.uniform(-0.05, 0.05, dyn.k),
                a=r.uniform(-1.0, 1.0, dyn.k),
            )
            st, out = ctrl.step(st, q, v, ref, r.uniform(-1, 1, dyn.k))
            steps.append((out.tau, out.eps, np.asarray(out.J_inv), st.beta_hat, st.mu_hat))
        results.append(steps)
    for a, b in zip(*results, strict=True):
        for xa, xb in zip(a, b, strict=True):
            np.testing.assert_allclose(xa, xb, rtol=1e-10, atol=1e-13)


def test_the_stations_feed_the_law_what_eqs_14_15_ask():
    """One station step of each role from rest against the golden step: the console passes
    x_imp_m = home + the response of (9) and f_sur (its reading), the slave x_imp_s = home + the
    response of (8) driven by -f_env and f_env, each with the station's own beta_hat(0)."""
    cfg, dt = PRESETS["table1"], 1e-3
    for role, spec in ROLES.items():
        dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
        beta0 = dyn.parameters()
        hat = _hat_model(spec, np.ones(dyn.n))
        q = np.array(spec.home_qpos)  # at home: a small error, no torque saturation
        v = np.full(dyn.n, 0.01)
        home = dyn.task_position(spec.home_qpos)
        f = np.array([0.3, -0.2, 0.1])[: dyn.k]
        zero = np.zeros(dyn.n)
        if role == "master":
            st = ConsoleStation(cfg, dyn, beta0, dt, home)
            tau, _, _ = st.step(0.0, Reading(0.0, q, v, f, None), None)
            o = st.imp_out
            ref = ImpedanceOutput(x=home + o.x, v=o.v, a=o.a)
        else:
            st = SlaveStation(cfg, dyn, beta0, dt, home)
            tau, _, _ = st.step(0.0, Reading(0.0, q, v, f), None)
            e, e_dot = st.imp_state.e, st.imp_state.e_dot
            imp = cfg.slave.impedance
            m, c, kk = imp.m[0], imp.c[0], imp.k[0]
            a = (-f - c * e_dot - kk * e) / m  # Eq. (8): m e'' + c e' + k e = -f_env
            ref = ImpedanceOutput(x=home + e, v=e_dot, a=a)
        gains = getattr(cfg, role).gains
        mu = gains.adaptation.mu0
        golden, _, _ = golden_step(
            hat, spec.ee_site, list(spec.task_axes), q, v, ref, np.zeros(dyn.k), f, role,
            gains, mu, zero, zero, dt,
        )  # fmt: skip
        assert np.max(np.abs(golden)) < st.safety.tau_max  # no saturation in the way
        np.testing.assert_allclose(tau, golden, rtol=0, atol=1e-7 * np.max(np.abs(golden)))
