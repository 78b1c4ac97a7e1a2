"""Tests of common.dynamics (Eqs. (1)-(7), Properties 1 and 2).

Every check compares against an independent computation: Pinocchio's separate routines (CRBA,
Christoffel Coriolis matrix, generalised gravity, RNEA), MuJoCo's own dynamics for the same MJCF,
closed forms (the second formula for the operational-space inertia) or finite differences.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import numpy.typing as npt
import pinocchio as pin
import pytest

from common.dynamics import SIGMA_MIN, V_EPS_RAD_S, RobotDynamics, _pinv_kernel, _regular_pinv
from common.errors import ConfigError, DynamicsError, SingularJacobianError
from sim.robots import ARM6, ARM7, MASTER, SLAVE, RobotSpec

Arr = npt.NDArray[np.float64]
N_STATES = 20
TOL = 1e-9


class MjRef:
    """MuJoCo's own dynamics for the same MJCF (the independent reference)."""

    def __init__(self, spec: RobotSpec) -> None:
        self.m = mujoco.MjModel.from_xml_path(str(spec.mjcf))
        self.d = mujoco.MjData(self.m)
        self.site = spec.ee_site

    def _set(self, q: Arr, v: Arr) -> None:
        self.d.qpos[:] = q
        self.d.qvel[:] = v
        mujoco.mj_forward(self.m, self.d)

    def mass(self, q: Arr) -> Arr:
        self._set(q, np.zeros_like(q))
        M = np.zeros((self.m.nv, self.m.nv))
        mujoco.mj_fullM(self.m, self.d, M)
        return M

    def bias(self, q: Arr, v: Arr) -> Arr:
        """C(q, v) v + G(q)."""
        self._set(q, v)
        return self.d.qfrc_bias.copy()

    def coriolis_times(self, q: Arr, v: Arr, w: Arr) -> Arr:
        """C(q, v) w by polarisation of the quadratic form bias(q, v) - G(q)."""
        return 0.25 * (self.bias(q, v + w) - self.bias(q, v - w))

    def site_pos(self, q: Arr) -> Arr:
        self._set(q, np.zeros_like(q))
        return self.d.site(self.site).xpos.copy()

    def qacc(self, q: Arr, v: Arr, tau: Arr) -> Arr:
        """Forward dynamics qdd = M^-1 (tau - C v - G)."""
        self.d.qpos[:] = q
        self.d.qvel[:] = v
        self.d.ctrl[:] = tau
        mujoco.mj_forward(self.m, self.d)
        return self.d.qacc.copy()


def _dyn(spec: RobotSpec, damping: float = 0.0) -> RobotDynamics:
    return RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=damping)


@pytest.fixture(scope="module", params=[SLAVE, MASTER], ids=lambda s: s.name)
def arm(request: pytest.FixtureRequest) -> tuple[RobotSpec, RobotDynamics, MjRef]:
    spec: RobotSpec = request.param
    return spec, _dyn(spec), MjRef(spec)


def _states(spec: RobotSpec, seed: int, n: int = N_STATES) -> list[tuple[Arr, ...]]:
    """Random (q, qd, psi1, psi2, fv, fc) around home, kept away from singular configurations."""
    rng = np.random.default_rng(seed)
    home = np.array(spec.home_qpos)
    dof = len(home)
    return [
        (
            home + rng.uniform(-0.6, 0.6, dof),
            rng.normal(0.0, 1.0, dof),
            rng.normal(0.0, 2.0, dof),
            rng.normal(0.0, 1.0, dof),
            rng.uniform(0.0, 0.5, dof),
            rng.uniform(0.0, 0.3, dof),
        )
        for _ in range(n)
    ]


def _fd(f: Callable[[Arr], Arr], q: Arr, v: Arr, h: float = 1e-6) -> Arr:
    """Central difference of f along q + t v at t = 0 (the time derivative for qd = v)."""
    return (f(q + h * v) - f(q - h * v)) / (2.0 * h)


def _fd_jac(f: Callable[[Arr], Arr], q: Arr) -> Arr:
    """Central-difference Jacobian of f at q, columns per joint."""
    return np.column_stack([_fd(f, q, e) for e in np.eye(len(q))])


def _friction_ref(v: Arr, fv: Arr, fc: Arr) -> Arr:
    return fv * v + fc * np.tanh(v / V_EPS_RAD_S)


# ---- Property 1 / Eq. (7) ---------------------------------------------------------------------


def test_regressor_matches_pinocchio_separate_routines(arm) -> None:
    _, dyn, _ = arm
    m = dyn.model
    d = m.createData()
    for q, v, p1, p2, fv, fc in _states(arm[0], seed=1):
        M = pin.crba(m, d, q)
        C = pin.computeCoriolisMatrix(m, d, q, v)
        G = pin.computeGeneralizedGravity(m, d, q)
        ref = M @ p1 + C @ p2 + G + _friction_ref(v, fv, fc)
        Y = dyn.regressor(q, v, p1, p2)
        assert Y.shape == (dyn.n, dyn.n_params)
        np.testing.assert_allclose(Y @ dyn.parameters(fv, fc), ref, atol=TOL, rtol=0)


def test_regressor_matches_mujoco(arm) -> None:
    spec, dyn, mj = arm
    for q, v, p1, p2, fv, fc in _states(spec, seed=2):
        G = mj.bias(q, np.zeros_like(q))
        ref = mj.mass(q) @ p1 + mj.coriolis_times(q, v, p2) + G + _friction_ref(v, fv, fc)
        np.testing.assert_allclose(
            dyn.regressor(q, v, p1, p2) @ dyn.parameters(fv, fc), ref, atol=TOL, rtol=0
        )
        # psi2 = qd: C qd + G is MuJoCo's bias force directly.
        np.testing.assert_allclose(
            dyn.regressor(q, v, np.zeros_like(q), v) @ dyn.parameters(),
            mj.bias(q, v),
            atol=TOL,
            rtol=0,
        )


def test_joint_space_terms_match_mujoco(arm) -> None:
    spec, dyn, mj = arm
    for q, v, _, p2, _, _ in _states(spec, seed=3, n=5):
        M = dyn.mass(q)
        np.testing.assert_allclose(M, mj.mass(q), atol=TOL, rtol=0)
        np.testing.assert_allclose(M, M.T, atol=0, rtol=0)
        np.testing.assert_allclose(dyn.coriolis(q, v) @ p2, mj.coriolis_times(q, v, p2), atol=TOL)
        np.testing.assert_allclose(dyn.gravity(q), mj.bias(q, np.zeros_like(q)), atol=TOL)


def test_inverse_dynamics_at_rest_is_gravity(arm) -> None:
    spec, dyn, mj = arm
    z = np.zeros(dyn.n)
    for q, *_ in _states(spec, seed=4, n=5):
        g_rnea = pin.rnea(dyn.model, dyn.model.createData(), q, z, z)
        np.testing.assert_allclose(dyn.gravity(q), g_rnea, atol=1e-12)
        np.testing.assert_allclose(dyn.inverse_dynamics(q, z, z), g_rnea, atol=1e-12)
        np.testing.assert_allclose(dyn.regressor(q, z, z, z) @ dyn.parameters(), g_rnea, atol=TOL)
        np.testing.assert_allclose(g_rnea, mj.bias(q, z), atol=TOL)


def test_friction_columns_are_smooth_sign() -> None:
    dyn = _dyn(SLAVE)
    v = np.array([0.5, -2e-3])
    F = dyn.friction(v, 0.1, np.array([0.2, 0.3]))
    np.testing.assert_allclose(F, [0.05 + 0.2 * np.tanh(500.0), -2e-4 + 0.3 * np.tanh(-2.0)])
    np.testing.assert_array_equal(dyn.friction(np.zeros(2), 1.0, 1.0), [0.0, 0.0])


# ---- Property 2 ---------------------------------------------------------------------------------


def test_joint_space_skew_symmetry(arm) -> None:
    spec, dyn, _ = arm
    for q, v, *_ in _states(spec, seed=5, n=10):
        M_dot = _fd(dyn.mass, q, v)
        C = dyn.coriolis(q, v)
        S = M_dot - 2.0 * C
        np.testing.assert_allclose(S + S.T, 0.0, atol=1e-8)
        np.testing.assert_allclose(M_dot, C + C.T, atol=1e-8)


def test_cartesian_skew_symmetry(arm) -> None:
    spec, dyn, _ = arm
    for q, v, *_ in _states(spec, seed=6, n=10):
        # Along q(t) = q + t v, M_x depends on q only.
        M_x_dot = _fd(lambda qq: dyn.cartesian(qq, 0.0 * qq).M_x, q, v)
        S = M_x_dot - 2.0 * dyn.cartesian(q, v).C_x
        scale = max(1.0, float(np.abs(M_x_dot).max()))
        np.testing.assert_allclose((S + S.T) / scale, 0.0, atol=1e-7)


# ---- Eq. (6) ------------------------------------------------------------------------------------


def test_cartesian_inertia_second_formula(arm) -> None:
    spec, dyn, mj = arm
    for q, v, *_ in _states(spec, seed=7, n=10):
        J = dyn.jacobian(q)
        M = mj.mass(q)
        M_x_ref = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        M_x = dyn.cartesian(q, v).M_x
        np.testing.assert_allclose(M_x, M_x_ref, rtol=1e-9, atol=1e-9 * np.abs(M_x_ref).max())


def test_jacobian_and_position_against_finite_differences(arm) -> None:
    spec, dyn, mj = arm
    axes = list(spec.task_axes)
    for q, v, *_ in _states(spec, seed=8, n=10):
        np.testing.assert_allclose(dyn.task_position(q), mj.site_pos(q)[axes], atol=1e-12)
        J_fd = _fd_jac(lambda qq: mj.site_pos(qq)[axes], q)
        np.testing.assert_allclose(dyn.jacobian(q), J_fd, atol=1e-8)
        J_dot_fd = _fd(dyn.jacobian, q, v)
        np.testing.assert_allclose(dyn.jacobian_dot(q, v), J_dot_fd, atol=1e-7)


def test_kinematics_combined_call(arm) -> None:
    spec, dyn, _ = arm
    for q, v, *_ in _states(spec, seed=9, n=5):
        x, x_dot, J, J_dot = dyn.kinematics(q, v)
        np.testing.assert_allclose(x, dyn.task_position(q), atol=1e-14)
        np.testing.assert_allclose(J, dyn.jacobian(q), atol=1e-14)
        np.testing.assert_allclose(J_dot, dyn.jacobian_dot(q, v), atol=1e-14)
        np.testing.assert_allclose(x_dot, _fd(dyn.task_position, q, v), atol=1e-8)


def test_gravity_force_against_virtual_work(arm) -> None:
    """J^T G_x = G: G_x times the finite-difference Jacobian gives MuJoCo's gravity torque."""
    spec, dyn, mj = arm
    axes = list(spec.task_axes)
    for q, v, *_ in _states(spec, seed=10, n=5):
        J_fd = _fd_jac(lambda qq: mj.site_pos(qq)[axes], q)
        G_x = dyn.cartesian(q, v).G_x
        np.testing.assert_allclose(J_fd.T @ G_x, mj.bias(q, np.zeros(dyn.n)), atol=1e-8)


def test_cartesian_equation_of_motion_against_mujoco(arm) -> None:
    """Eq. (3)/(4): M_x xdd + C_x xd + G_x + F_x = J^-T tau, with xdd from MuJoCo's qacc."""
    spec, dyn, mj = arm
    rng = np.random.default_rng(11)
    for q, v, _, _, fv, fc in _states(spec, seed=11, n=10):
        tau = rng.normal(0.0, 0.5, dyn.n)
        F = _friction_ref(v, fv, fc)
        qdd = mj.qacc(q, v, tau - F)  # the friction torque is part of the plant here
        cd = dyn.cartesian(q, v, fv, fc)
        x_dot = cd.J @ v
        x_ddot = cd.J @ qdd + cd.J_dot @ v
        lhs = cd.M_x @ x_ddot + cd.C_x @ x_dot + cd.G_x + cd.F_x
        rhs = np.linalg.solve(cd.J.T, tau)
        np.testing.assert_allclose(lhs, rhs, atol=1e-9 * max(1.0, np.abs(rhs).max()))


def test_task_inverse_square() -> None:
    dyn = _dyn(MASTER)
    J = dyn.jacobian(np.array(MASTER.home_qpos))
    np.testing.assert_allclose(dyn.task_inverse(J), np.linalg.inv(J), atol=1e-12)


# ---- singularities ------------------------------------------------------------------------------


def test_singular_slave_raises_without_damping() -> None:
    dyn = _dyn(SLAVE)
    q = np.array([0.3, 0.0])  # fully stretched
    with pytest.raises(SingularJacobianError, match="sigma_min"):
        dyn.task_inverse(dyn.jacobian(q))
    with pytest.raises(SingularJacobianError):
        dyn.cartesian(q, np.array([0.1, 0.2]))


@pytest.mark.parametrize("elbow", [0.0, 1e-6, 1e-3, 0.05])
def test_singular_slave_is_finite_with_damping(elbow: float) -> None:
    dyn = _dyn(SLAVE, damping=0.05)
    q = np.array([0.3, elbow])
    cd = dyn.cartesian(q, np.array([0.1, -0.2]), fv=0.1, fc=0.05)
    for a in (cd.M_x, cd.C_x, cd.G_x, cd.F_x, cd.J, cd.J_dot, dyn.task_inverse(cd.J)):
        assert np.isfinite(a).all()


def test_damped_inverse_is_continuous_at_threshold() -> None:
    dyn = _dyn(SLAVE, damping=0.05)
    J = np.diag([0.4, SIGMA_MIN])
    above = dyn.task_inverse(J * (1.0 + 1e-9))
    below = dyn.task_inverse(J * (1.0 - 1e-9))
    np.testing.assert_allclose(above, below, rtol=1e-6)
    # At the singularity: Tikhonov form J^T (J J^T + damping^2 I)^-1 (independent of the SVD).
    Js = dyn.jacobian(np.array([0.3, 0.0]))
    ref = Js.T @ np.linalg.inv(Js @ Js.T + 0.05**2 * np.eye(2))
    np.testing.assert_allclose(dyn.task_inverse(Js), ref, atol=1e-12)


def test_nan_jacobian_raises() -> None:
    dyn = _dyn(SLAVE, damping=0.05)
    with pytest.raises(DynamicsError):
        dyn.task_inverse(np.full((2, 2), np.nan))


# ---- 6- and 7-DOF benchmark arms ----------------------------------------------------------------


@pytest.mark.parametrize("spec", [ARM6, ARM7], ids=lambda s: s.name)
def test_big_arms(spec: RobotSpec) -> None:
    dyn = _dyn(spec)
    mj = MjRef(spec)
    assert (dyn.n, dyn.k) == (len(spec.joints), 6)
    assert dyn.n_params == 12 * dyn.n
    for q, v, p1, p2, fv, fc in _states(spec, seed=12, n=5):
        ref = (
            mj.mass(q) @ p1
            + mj.coriolis_times(q, v, p2)
            + mj.bias(q, 0 * q)
            + _friction_ref(v, fv, fc)
        )
        np.testing.assert_allclose(
            dyn.regressor(q, v, p1, p2) @ dyn.parameters(fv, fc), ref, atol=1e-8, rtol=0
        )
    J = dyn.jacobian(np.array(spec.home_qpos))
    Ji = dyn.task_inverse(J)
    assert Ji.shape == (dyn.n, 6)
    np.testing.assert_allclose(J @ Ji, np.eye(6), atol=1e-10)
    np.testing.assert_allclose(Ji, J.T @ np.linalg.inv(J @ J.T), atol=1e-10)  # right pinv
    if dyn.n == 6:
        np.testing.assert_allclose(Ji @ J, np.eye(6), atol=1e-10)


@pytest.mark.parametrize("spec", [ARM6, ARM7], ids=lambda s: s.name)
def test_the_cholesky_fast_path_is_the_pseudo_inverse_and_only_above_the_threshold(
    spec: RobotSpec,
) -> None:
    """task_inverse's fast path for the 6/7-DOF arms (J^T (J J^T)^-1 by Cholesky, no LAPACK):
    where it answers, the SVD's smallest singular value is above sigma_min and the answer is
    NumPy's pinv (an SVD) to 1e-10 of its size; where s_min < sigma_min it refuses (the damped
    SVD path answers); NaN and inf are refused; the compiled kernel gives the same bits."""
    dyn = _dyn(spec, damping=0.05)
    s4 = dyn.sigma_min**4
    rng = np.random.default_rng(5)
    answered = below = 0
    for scale in (1.0, 0.05, 0.02, 0.01, 0.003):  # the last row scaled down past the threshold
        for _ in range(40):
            J = dyn.jacobian(rng.uniform(-1.5, 1.5, dyn.n)) * np.r_[np.ones(5), scale][:, None]
            s_min = np.linalg.svd(J, compute_uv=False)[-1]
            fast = _regular_pinv(J.tolist(), s4)
            out = np.empty((dyn.n, dyn.k))
            assert _pinv_kernel(J, s4, out) is (fast is not None)
            below += s_min < dyn.sigma_min
            if fast is None:
                continue
            answered += 1
            assert s_min >= dyn.sigma_min  # never an answer below the threshold
            assert out.tolist() == fast
            want = np.linalg.pinv(J)
            np.testing.assert_allclose(fast, want, atol=1e-10 * np.abs(want).max(), rtol=0)
            np.testing.assert_array_equal(dyn.task_inverse(J), np.array(fast))
    assert answered > 60 and below > 20  # both sides of the threshold were drawn
    for bad in (np.nan, np.inf):
        J = dyn.jacobian(np.zeros(dyn.n))
        J[2, 3] = bad
        assert _regular_pinv(J.tolist(), s4) is None
        assert not _pinv_kernel(J, s4, np.empty((dyn.n, dyn.k)))


@pytest.mark.parametrize("spec", [ARM6, ARM7], ids=lambda s: s.name)
def test_big_arm_orientation_rows(spec: RobotSpec) -> None:
    """Angular rows of J: world angular velocity, from finite differences of the site rotation."""
    dyn = _dyn(spec)
    mj = MjRef(spec)
    q = np.array(spec.home_qpos) + 0.1
    v = np.linspace(-1.0, 1.0, dyn.n)

    def rot(qq: Arr) -> Arr:
        mj.site_pos(qq)
        return mj.d.site(spec.ee_site).xmat.reshape(3, 3).copy()

    omega_hat = _fd(rot, q, v) @ rot(q).T
    omega = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
    np.testing.assert_allclose((dyn.jacobian(q) @ v)[3:], omega, atol=1e-8)


# ---- parameters ---------------------------------------------------------------------------------


def test_parameters_layout_and_mass() -> None:
    dyn = _dyn(SLAVE)
    beta = dyn.parameters(fv=[1.0, 2.0], fc=[3.0, 4.0])
    assert beta.shape == (dyn.n_params,) == (24,)
    np.testing.assert_allclose(
        beta[[0, 10]], [0.80, 0.50 + 0.02 + 0.0005]
    )  # tool + tip merge into link2
    np.testing.assert_allclose(beta[20:], [1.0, 2.0, 3.0, 4.0])


def test_with_parameter_error_is_physically_consistent() -> None:
    dyn = _dyn(MASTER)
    beta = dyn.parameters()
    rng = np.random.default_rng(13)
    pert = dyn.with_parameter_error(rng, 0.3)
    assert not np.allclose(pert, beta)
    for b in range(dyn.n_bodies):
        p, p0 = pert[10 * b : 10 * b + 10], beta[10 * b : 10 * b + 10]
        ratio = p[0] / p0[0]
        assert 0.7 <= ratio <= 1.3
        np.testing.assert_allclose(p, ratio * p0, rtol=1e-12)
        inertia = pin.Inertia.FromDynamicParameters(p)
        assert inertia.mass > 0
        assert np.all(np.linalg.eigvalsh(inertia.inertia) > 0)  # about the COM
    np.testing.assert_array_equal(dyn.with_parameter_error(rng, 0.0), beta)
    with pytest.raises(ConfigError):
        dyn.with_parameter_error(rng, 1.5)


def test_config_errors() -> None:
    with pytest.raises(ConfigError, match="not in model"):
        RobotDynamics.from_mjcf(SLAVE.mjcf, "nope", (0, 1))
    with pytest.raises(ConfigError, match="task_axes"):
        RobotDynamics.from_mjcf(SLAVE.mjcf, "tool_tip", (0, 0))


def test_task_inverse_when_the_determinant_underflows() -> None:
    """Found by the station fuzz test: q2 = 3.9e-184 (stretched) made det^2 underflow to 0 in the
    closed-form fast path; the SVD path must take over (damped or SingularJacobianError)."""
    dyn = RobotDynamics.from_mjcf(SLAVE.mjcf, SLAVE.ee_site, SLAVE.task_axes, damping=0.05)
    Jinv = dyn.task_inverse(dyn.jacobian(np.array([0.0, 3.865586241362762e-184])))
    assert np.all(np.isfinite(Jinv))
    strict = _dyn(SLAVE)
    with pytest.raises(SingularJacobianError):
        strict.task_inverse(strict.jacobian(np.array([0.0, 3.865586241362762e-184])))
