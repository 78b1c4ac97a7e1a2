"""Bilateral robust adaptive impedance controller (BRAIC), Eqs. (10)-(16), (22) and (24).

One controller instance per robot; the same law serves the master (role "master") and the slave
(role "slave"), which differ only in the measured-force feed-forward of Eqs. (14)-(15):

    tau_m = Y_m beta_hat_m - J_m^T f_sur - J_m^T mu_hat_m tanh(slope eps_m)        (14)
    tau_s = Y_s beta_hat_s + J_s^T f_env - J_s^T mu_hat_s tanh(slope eps_s)        (15)

with, per robot (Cartesian, task axes only):

    x~      = x - x_imp                                           tracking error
    eps     = x~' + eta1 x~ + eta2 int x~ dt                       (10)
    x_ref'  = x_imp' - eta1 x~ - eta2 int x~ dt                    (11)
    x_ref'' = x_imp'' - eta1 x~' - eta2 x~                         (d/dt of 11)
    psi2    = J^-1 x_ref'                                          (16)
    psi1    = J^-1 (-eta3 eps + x_ref'' - J' psi2)                 (16)
    Y       = Y(q, q', psi1, psi2)                                 (7)
    beta_hat' = -H Y^T J^-1 eps                                    (22)
    mu_hat'   = gamma ||eps||_1                                    (24)

sgn is replaced by tanh(slope eps) as in the paper's Sec. 6 (slope 150), optionally with the slope
capped so that slope * mu_hat stays discrete-time stable (Gains.robust_gain_max). The step function is pure:
state and measurements in, torques and the new state out. The adaptation integrates with the
explicit Euler rule over the control period; `Adaptation.law = "robust"` adds the dead-zone and the
box projection documented in common.config.Adaptation.
"""

from __future__ import annotations

import math
from operator import mul
from typing import Literal, NamedTuple

import numpy as np

from common import jit, ordered
from common.config import Gains, per_axis
from common.dynamics import (
    RobotDynamics,
    assemble_regressor_kernel,
    polarisation_kernel,
    task_inverse_kernel,
)
from common.impedance import ImpedanceOutput

Role = Literal["master", "slave"]
Matrix = list[list[float]] | np.ndarray  # rows of Python floats (small arms) or an array

_ROWS_MAX = 9  # k * n up to which the step keeps its matrices as rows of Python floats


class BraicState(NamedTuple):
    """Controller memory: integral of x~, parameter estimate beta_hat, robust gain mu_hat.

    A NamedTuple (immutable, and cheaper to build every period than a frozen dataclass).
    """

    x_int: np.ndarray  # (k,) int x~ dt [m s]
    beta_hat: np.ndarray  # (p,)
    mu_hat: float  # [N]


class FusedOperands(NamedTuple):
    """What ``front_kernel`` and ``back_kernel`` take besides a step's inputs: the controller's
    constants and scratch (``Braic.fused_operands``)."""

    rows: np.ndarray  # (k,) task rows of the 6-D frame quantities
    front_p: np.ndarray  # front_kernel's P
    JJ: np.ndarray  # (2, k, n) scratch: J, J'
    S: np.ndarray  # (4, n) scratch: psi1, psi2, w1, w2
    psi1: np.ndarray  # S's rows the torque regressors take (views)
    w1: np.ndarray
    w2: np.ndarray
    Y: np.ndarray  # (n, p) scratch: the regressor
    w: np.ndarray  # (n,) scratch: J^-1 eps
    back_c: np.ndarray  # back_kernel's C
    back_p: np.ndarray  # back_kernel's P


class BraicOutput(NamedTuple):
    """What one step computed (all for telemetry; tau goes to the motors)."""

    tau: np.ndarray  # (n,) joint torques [N m]
    eps: np.ndarray  # (k,) sliding surface [m/s]
    x: np.ndarray  # (k,) measured task position [m]
    x_dot: np.ndarray  # (k,) measured task velocity [m/s]
    x_tilde: np.ndarray  # (k,) x - x_imp [m]
    J_inv: Matrix  # (n, k) task inverse J^-1 at q (rows of floats for small arms), for limits


def parameter_scale(
    beta0: np.ndarray, n_bodies: int, n_joints: int, length: float, friction: float
) -> np.ndarray:
    """Physical size s_j of each parameter of beta (layout of RobotDynamics.parameters).

    Per body [m, m c (3), Ixx, Ixy, Iyy, Ixz, Iyz, Izz]: m_b, m_b l, m_b l^2; then 2 n friction
    coefficients: `friction`.
    """
    per_body = []
    for b in range(n_bodies):
        m = max(abs(float(beta0[10 * b])), 1e-6)
        per_body.append([m] + [m * length] * 3 + [m * length**2] * 6)
    return np.concatenate([np.ravel(per_body), np.full(2 * n_joints, friction)])


def _as_list(a: np.ndarray, k: int) -> list[float]:
    """A (k,) vector as Python floats (the step's small-vector algebra runs on floats)."""
    if type(a) is np.ndarray and a.shape == (k,):
        return a.tolist()  # type: ignore[no-any-return]
    return np.broadcast_to(np.asarray(a, dtype=float), (k,)).tolist()  # type: ignore[no-any-return]


class Braic:
    """BRAIC for one robot (role "master" uses Eq. 14, role "slave" Eq. 15).

    The step does its k- and n-vector algebra on Python floats (cheaper than NumPy calls on
    tiny arrays) in the same operation order as the equations above; the matrices J, J^-1 and
    J' are rows of floats too when k n <= 9 (the 2- and 3-DOF arms) and arrays above. Every
    product, the regressor's ``Y beta`` and ``Y^T w`` included, is summed in common.ordered's
    fixed order (not by the BLAS, whose order depends on the machine).
    """

    def __init__(self, dyn: RobotDynamics, gains: Gains, dt: float, role: Role) -> None:
        if role not in ("master", "slave"):
            raise ValueError(f"role must be 'master' or 'slave', got {role!r}")
        self.dyn = dyn
        self.gains = gains
        self.dt = dt
        self.role = role
        self._force_sign = -1.0 if role == "master" else 1.0
        ad = gains.adaptation
        self._H = per_axis(ad.H, dyn.n_params)  # diagonal of H, (p,)
        self._robust = ad.law == "robust"
        self._lo: np.ndarray | None = None
        self._hi: np.ndarray | None = None
        self._H_eff = self._H
        self._dt_H = dt * self._H_eff  # (p,) Euler factor of (22)
        self._dt_gamma = dt * ad.gamma  # Euler factor of (24)
        self._dt_sigma = dt * ad.leakage  # Euler factor of the leakage on (24)
        self._dt_sigma_b = dt * ad.beta_leakage  # Euler factor of the leakage on (22)
        self._beta0: np.ndarray | None = None
        self._eta = (float(gains.eta1), float(gains.eta2), float(gains.eta3))
        self._tanh_slope = gains.tanh_slope
        self._robust_gain_max = gains.robust_gain_max
        self._rows = dyn.k * dyn.n <= _ROWS_MAX
        self.compiled = jit.enabled()  # BHT_KERNELS (common.jit): the kernels, or the reference
        self._w = np.zeros(dyn.n)
        # the fused step (_step_fused): scratch for its two kernels, read within one step only
        self._S = np.zeros((4, dyn.n))  # rows psi1, psi2, w1, w2 (each row contiguous)
        self._psi1, self._psi2, self._w1, self._w2 = self._S
        self._JJ = np.zeros((2, dyn.k, dyn.n))  # J, J'
        self._Y = np.zeros((dyn.n, dyn.n_params))  # its friction block stays 0 off the diagonals
        s2, s4 = dyn.inverse_bounds
        self._front_p = np.array([dt, *self._eta, s2, s4])  # front_kernel's constants
        self._back_c: np.ndarray | None = None  # back_kernel's (4, p) and scalars: initial_state
        self._back_p = np.empty(0)
        if self.compiled:  # load (or compile) them now, not on the first control period
            dyn.warm_kernels()
            _warm_kernels(dyn.k, dyn.n, dyn.n_params)

    def initial_state(self, beta0: np.ndarray) -> BraicState:
        """Start from the model's parameter guess beta0 (p,); sets the projection box around it."""
        beta0 = np.asarray(beta0, dtype=float).copy()
        if beta0.shape != (self.dyn.n_params,):
            raise ValueError(f"beta0 must have shape ({self.dyn.n_params},), got {beta0.shape}")
        ad = self.gains.adaptation
        if self._robust:
            scale = parameter_scale(
                beta0, self.dyn.n_bodies, self.dyn.n, ad.length_scale, ad.friction_scale
            )
            self._H_eff = self._H * scale**2
            half = ad.beta_rel * np.maximum(np.abs(beta0), scale)
            fric = slice(10 * self.dyn.n_bodies, None)  # the 2 n friction coefficients
            half[fric] = np.maximum(half[fric], ad.friction_box)
            self._lo, self._hi = beta0 - half, beta0 + half
            # physical consistency: viscous and Coulomb coefficients are not negative (the truth
            # of every plant is >= 0, so the box still contains it)
            self._lo[fric] = np.maximum(self._lo[fric], 0.0)
        else:
            self._H_eff = self._H
        self._dt_H = self.dt * self._H_eff
        self._beta0 = beta0.copy()
        box = self._robust and self._lo is not None
        lo, hi = (self._lo, self._hi) if box else (self._dt_H, self._dt_H)
        self._back_c = np.ascontiguousarray([self._dt_H, lo, hi, self._beta0])
        self._back_p = np.array([self._force_sign, self.dyn.n_inertial, self._robust,
                                 ad.dead_zone, self._dt_gamma, box, ad.mu_max,
                                 self._dt_sigma_b])  # fmt: skip
        return BraicState(x_int=np.zeros(self.dyn.k), beta_hat=beta0, mu_hat=float(ad.mu0))

    @property
    def projection_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) (p,) of the box projection of beta_hat, set by initial_state; None with
        law = 'pure' or before initial_state."""
        if self._lo is None or self._hi is None:
            return None
        return self._lo.copy(), self._hi.copy()

    def step(
        self,
        state: BraicState,
        q: np.ndarray,
        v: np.ndarray,
        ref: ImpedanceOutput,
        f_meas: np.ndarray,
    ) -> tuple[BraicState, BraicOutput]:
        """One control period.

        q, v: joint position/velocity (n,). ref: the impedance response x_imp, x_imp', x_imp'' (k,).
        f_meas: f_sur (master) or f_env (slave), task axes (k,) [N].
        """
        if self.compiled:
            return self._step_fused(state, q, v, ref, f_meas)
        dyn, dt = self.dyn, self.dt
        e1, e2, e3 = self._eta
        k = dyn.k
        x, xd, J, Jd = dyn.kinematics(q, v)
        if self._rows:  # small arm: matrices as rows of floats
            Jm: Matrix = J.tolist()  # k rows of n
            Ji: Matrix = dyn.task_inverse_rows(Jm)  # n rows of k
            Jdm: Matrix = Jd.tolist()
        else:  # larger arm: NumPy matrix-vector products are cheaper
            Jm, Ji, Jdm = J, dyn.task_inverse(J), Jd
        xt, x_int, eps, xr_dot, xr_ddot = [], [], [], [], []
        for xj, xdj, rx, rv, ra, ij in zip(
            x.tolist(),
            xd.tolist(),
            _as_list(ref.x, k),
            _as_list(ref.v, k),
            _as_list(ref.a, k),
            _as_list(state.x_int, k),
            strict=True,
        ):
            t = xj - rx  # x~
            td = xdj - rv  # x~'
            i = ij + t * dt  # int x~ dt
            xt.append(t)
            x_int.append(i)
            eps.append(td + e1 * t + e2 * i)  # (10)
            xr_dot.append(rv - e1 * t - e2 * i)  # (11)
            xr_ddot.append(ra - e1 * td - e2 * t)
        psi2 = _matvec(Ji, xr_dot)  # (16)
        u = []
        for ej, aj, bj in zip(eps, xr_ddot, _matvec(Jdm, psi2), strict=True):
            u.append(-e3 * ej + aj - bj)
        psi1 = _matvec(Ji, u)  # (16)
        Y = dyn.regressor_scratch(q, v, psi1, psi2)  # (n, p), Eq. (7); valid until next call
        mu = state.mu_hat
        slope = self._slope(mu)
        sign = self._force_sign
        h = []  # sign f_meas - mu_hat tanh(slope eps), (k,)
        for fj, ej in zip(_as_list(f_meas, k), eps, strict=True):
            h.append(sign * fj - mu * math.tanh(slope * ej))
        tau = np.array(ordered.matvec(Y, state.beta_hat))  # (14)/(15): Y beta_hat + J^T h
        tau += _matvec_t(Jm, h)
        new = self._adapt(state, x_int, eps, Y, Ji)
        out = BraicOutput(tau=tau, eps=np.array(eps), x=x, x_dot=xd, x_tilde=np.array(xt), J_inv=Ji)
        return new, out

    def _step_compiled(
        self,
        state: BraicState,
        q: np.ndarray,
        v: np.ndarray,
        ref: ImpedanceOutput,
        f_meas: np.ndarray,
    ) -> tuple[BraicState, BraicOutput]:
        """``step`` with its arithmetic in compiled kernels around Pinocchio's calls (the
        reference is the float code of ``step`` and ``_adapt``; J^-1 is then an (n, k) array)."""
        dyn, k = self.dyn, self.dyn.k
        e1, e2, e3 = self._eta
        x, xd, J, Jd = dyn.kinematics(q, v)
        Ji = dyn.task_inverse_compiled(J)
        xt, x_int, eps = np.empty(k), np.empty(k), np.empty(k)  # new: they leave in the results
        psi1, psi2 = self._psi1, self._psi2  # scratch, read by the regressor only
        _surfaces_kernel(
            x, xd, _as_array(ref.x, k), _as_array(ref.v, k), _as_array(ref.a, k),
            _as_array(state.x_int, k), Ji, Jd, self.dt, e1, e2, e3, xt, x_int, eps, psi1, psi2,
        )  # fmt: skip
        Y = dyn.regressor_scratch_compiled(q, v, psi1, psi2)
        mu = state.mu_hat
        ad = self.gains.adaptation
        leak = self._dt_sigma * (mu - ad.mu0) if self._dt_sigma else 0.0
        box = self._robust and self._lo is not None
        lo, hi = (self._lo, self._hi) if box else (self._dt_H, self._dt_H)
        tau, w = np.empty(dyn.n), self._w  # tau: new, it leaves in the results; w: scratch
        total, peak = _torque_kernel(
            tau, Y, state.beta_hat, J, Ji, eps, _as_array(f_meas, k), self._force_sign, mu,
            self._slope(mu), w,
        )  # fmt: skip
        if not (self._robust and peak < ad.dead_zone):
            beta = np.empty(dyn.n_params)  # the new beta_hat (the state's is not changed)
            b0 = self._beta0 if self._beta0 is not None else state.beta_hat
            mu_new = _adapt_kernel(state.beta_hat, Y, w, beta, self._dt_H, mu, self._dt_gamma,
                                   total, leak, box, lo, hi, ad.mu_max, self._dt_sigma_b,
                                   b0)  # fmt: skip
        else:
            beta, mu_new = state.beta_hat, mu - leak
        new = BraicState(x_int=x_int, beta_hat=beta, mu_hat=mu_new)
        return new, BraicOutput(tau=tau, eps=eps, x=x, x_dot=xd, x_tilde=xt, J_inv=Ji)

    def _step_fused(
        self,
        state: BraicState,
        q: np.ndarray,
        v: np.ndarray,
        ref: ImpedanceOutput,
        f_meas: np.ndarray,
    ) -> tuple[BraicState, BraicOutput]:
        """``_step_compiled`` with its kernels fused into two, one after each group of Pinocchio
        calls: the kinematics pass, then ``front_kernel`` (task rows, J q', J^-1, the surfaces
        and psi of (10), (11), (16), the regressor's polarisation velocities); the two torque
        regressors, then ``back_kernel`` (Y, the torque (14)/(15), the adaptation (22), (24)).
        The same operations in the same order, so the same bits (tests/common/test_kernels.py).
        A J the fast inverse refuses takes ``_step_compiled`` (the SVD)."""
        if self._back_c is None:  # no initial_state: no projection box or beta_hat(0) yet
            return self._step_compiled(state, q, v, ref, f_meas)
        dyn, k = self.dyn, self.dyn.k
        qv, vv = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
        xf, J6, dJ6 = dyn.frame_jacobians(qv, vv)
        rows = np.empty((5, k))  # x, x', x~, int x~ dt, eps: new, they leave in the results
        Ji = np.empty((dyn.n, k))
        if not front_kernel(
            xf, J6, dJ6, dyn.task_rows, vv, _as_array(ref.x, k), _as_array(ref.v, k),
            _as_array(ref.a, k), _as_array(state.x_int, k), self._front_p, rows, self._JJ, Ji,
            self._S,
        ):  # fmt: skip
            return self._step_compiled(state, q, v, ref, f_meas)
        Ya, Yb = dyn.torque_regressors(qv, self._w1, self._psi1, self._w2)
        mu = state.mu_hat
        slope, leak = self.rates(mu)
        x, xd, xt, x_int, eps = rows[0], rows[1], rows[2], rows[3], rows[4]
        tau, beta = np.empty(dyn.n), np.empty(dyn.n_params)  # new: they leave in the results
        mu_new, adapted = back_kernel(
            Ya, Yb, vv, self._Y, tau, state.beta_hat, self._JJ, Ji, eps, _as_array(f_meas, k),
            self._w, beta, self._back_c, self._back_p, mu, slope, leak,
        )  # fmt: skip
        if not adapted:  # inside the dead-zone: beta_hat kept, mu_hat only leaks
            beta, mu_new = state.beta_hat, mu - leak
        new = BraicState(x_int=x_int, beta_hat=beta, mu_hat=mu_new)
        return new, BraicOutput(tau=tau, eps=eps, x=x, x_dot=xd, x_tilde=xt, J_inv=Ji)

    def fused_operands(self) -> FusedOperands | None:
        """The operands of the fused step's kernels, for a station that fuses its own per-tick
        arithmetic with the controller's: one kernel that ends in ``front_kernel`` after
        ``RobotDynamics.frame_jacobians``, one that starts with ``back_kernel`` after
        ``RobotDynamics.torque_regressors`` (console.station, slave_station.station). None where
        the fused step does not run: the reference path, or before ``initial_state``. Valid until the next ``initial_state``."""
        if not self.compiled or self._back_c is None:
            return None
        return FusedOperands(self.dyn.task_rows, self._front_p, self._JJ, self._S, self._psi1,
                             self._w1, self._w2, self._Y, self._w, self._back_c,
                             self._back_p)  # fmt: skip

    def rates(self, mu_hat: float) -> tuple[float, float]:
        """The two scalars ``back_kernel`` takes at mu_hat: the tanh slope and the leakage of
        mu_hat over this period, sigma dt (mu_hat - mu_hat(0)) (0 when sigma = 0)."""
        leak = self._dt_sigma * (mu_hat - self.gains.adaptation.mu0) if self._dt_sigma else 0.0
        return self._slope(mu_hat), leak

    def _slope(self, mu_hat: float) -> float:
        """tanh slope; with robust_gain_max set, widened so that slope * mu_hat <= robust_gain_max.

        Near eps = 0 the robust term mu_hat tanh(slope eps) is a damper of slope * mu_hat [N s/m];
        sampled at dt on an effective mass m it is stable only while slope * mu_hat * dt < 2 m.
        As mu_hat grows (law 24) the boundary layer therefore widens instead of destabilising a
        light arm; with robust_gain_max = None the paper's fixed slope is used.
        """
        slope, cap = self._tanh_slope, self._robust_gain_max
        if cap is None or mu_hat <= 0.0:
            return slope
        return min(slope, cap / mu_hat)

    def _adapt(
        self,
        state: BraicState,
        x_int: list[float],
        eps: list[float],
        Y: np.ndarray,
        Jinv: Matrix,
    ) -> BraicState:
        """Euler step of (22) and (24), with dead-zone and projection when law = 'robust', and
        the leakage -sigma (mu_hat - mu_hat(0)) on (24) when adaptation.leakage = sigma > 0, and
        -sigma_b (beta_hat - beta_hat(0)) on (22) outside the dead-zone when adaptation.beta_leakage
        = sigma_b > 0."""
        ad = self.gains.adaptation
        x_int_a = np.array(x_int)
        # leakage (sigma-modification) pulls mu_hat back towards mu_hat(0); none when sigma = 0
        leak = self._dt_sigma * (state.mu_hat - ad.mu0) if self._dt_sigma else 0.0
        if self._robust and max(map(abs, eps)) < ad.dead_zone:
            mu_in = state.mu_hat - leak if leak else state.mu_hat
            return BraicState(x_int=x_int_a, beta_hat=state.beta_hat, mu_hat=mu_in)
        grad = np.array(ordered.vecmat(_matvec(Jinv, eps), Y))  # (p,) Y^T J^-1 eps
        grad *= self._dt_H
        beta = np.subtract(state.beta_hat, grad, out=grad)  # (22)
        if self._dt_sigma_b and self._beta0 is not None:
            # sigma-modification of (22): bounded drift under unmodelled dynamics (docs/gains.md)
            beta -= self._dt_sigma_b * (state.beta_hat - self._beta0)
        mu = state.mu_hat + self._dt_gamma * ordered.total(map(abs, eps))  # (24)
        if leak:
            mu -= leak
        if self._robust and self._lo is not None and self._hi is not None:
            np.maximum(beta, self._lo, out=beta)  # box projection (= np.clip)
            np.minimum(beta, self._hi, out=beta)
            mu = min(mu, ad.mu_max)
        return BraicState(x_int=x_int_a, beta_hat=beta, mu_hat=mu)


def _as_array(a: np.ndarray | float, k: int) -> np.ndarray:
    """A (k,) float array for the kernels (a scalar or another shape is broadcast)."""
    if type(a) is np.ndarray and a.shape == (k,) and a.dtype == np.float64:
        return a
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (k,)))


def _matvec(A: Matrix, x: list[float]) -> list[float]:
    """A x, for A as rows of Python floats or as an array (sums left to right)."""
    if type(A) is not list:
        return ordered.matvec(A, x)
    if len(x) == 3:
        x0, x1, x2 = x
        return [a0 * x0 + a1 * x1 + a2 * x2 for a0, a1, a2 in A]
    if len(x) == 2:
        x0, x1 = x
        return [a0 * x0 + a1 * x1 for a0, a1 in A]
    return [ordered.total(map(mul, row, x)) for row in A]


def _matvec_t(A: Matrix, x: list[float]) -> list[float]:
    """A^T x, for A as rows of Python floats or as an array (sums left to right)."""
    if type(A) is not list:
        return ordered.vecmat(x, A)
    if len(x) == 3:
        x0, x1, x2 = x
        return [a0 * x0 + a1 * x1 + a2 * x2 for a0, a1, a2 in zip(*A, strict=True)]
    if len(x) == 2:
        x0, x1 = x
        return [a0 * x0 + a1 * x1 for a0, a1 in zip(*A, strict=True)]
    return [ordered.total(map(mul, col, x)) for col in zip(*A, strict=True)]


# ---- compiled kernels (common.jit); the reference is Braic.step and Braic._adapt ----------------


def _warm_kernels(k: int, n: int, p: int) -> None:
    """Call each kernel once on zeros of the step's types (their first call loads or compiles)."""
    vk, vn, vp, Jkn, Jnk = np.zeros(k), np.zeros(n), np.zeros(p), np.zeros((k, n)), np.zeros((n, k))
    _surfaces_kernel(vk, vk, vk, vk, vk, vk, Jnk, Jkn, 1e-3, 1.0, 1.0, 1.0, vk, vk, vk, vn, vn)
    Y = np.zeros((n, p))
    _torque_kernel(vn, Y, vp, Jkn, Jnk, vk, vk, 1.0, 1.0, 1.0, vn)
    _adapt_kernel(vp, Y, vn, vp.copy(), vp, 1.0, 1.0, 1.0, 0.0, True, vp, vp, 1.0, 0.0, vp)
    xf, J6, S = np.zeros(6), np.zeros((6, n)), np.zeros((4, n))
    JJ, ia = np.zeros((2, k, n)), np.arange(k)
    front_kernel(xf, J6, J6, ia, vn, vk, vk, vk, vk, np.ones(6), np.zeros((5, k)), JJ, Jnk, S)
    Ya = np.zeros((n, p - 2 * n))
    P = np.array([1.0, p - 2 * n, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0])
    back_kernel(Ya, Ya, vn, Y, vn, vp, JJ, Jnk, vk, vk, vn, vp.copy(), np.zeros((4, p)), P,
                 1.0, 1.0, 0.0)  # fmt: skip


@jit.kernel
def _surfaces_kernel(x, xd, rx, rv, ra, x_int, Ji, Jd, dt, e1, e2, e3, xt, xi, eps, psi1, psi2):  # type: ignore[no-untyped-def]
    """x~, int x~ dt, eps (10), psi1 and psi2 (16) of ``Braic.step``, in its operation order,
    into xt, xi, eps (k,) and psi1, psi2 (n,)."""
    k = x.shape[0]
    xr_dot, xr_ddot, b = np.empty(k), np.empty(k), np.empty(k)
    for j in range(k):
        t = x[j] - rx[j]
        td = xd[j] - rv[j]
        i = x_int[j] + t * dt
        xt[j], xi[j] = t, i
        eps[j] = td + e1 * t + e2 * i  # (10)
        xr_dot[j] = rv[j] - e1 * t - e2 * i  # (11)
        xr_ddot[j] = ra[j] - e1 * td - e2 * t
    ordered.matvec_k(Ji, xr_dot, psi2)  # (16)
    ordered.matvec_k(Jd, psi2, b)
    for j in range(k):
        xr_ddot[j] = -e3 * eps[j] + xr_ddot[j] - b[j]
    ordered.matvec_k(Ji, xr_ddot, psi1)  # (16)


@jit.kernel
def _torque_kernel(tau, Y, beta_hat, J, Ji, eps, f_meas, sign, mu, slope, w):  # type: ignore[no-untyped-def]  # fmt: skip
    """tau = Y beta_hat + J^T h of (14)/(15) into tau (n,); w = J^-1 eps; returns ||eps||_1 and
    ||eps||_inf, as ``Braic.step`` and ``Braic._adapt`` (products in common.ordered's order)."""
    n, k = tau.shape[0], eps.shape[0]
    ordered.matvec_k(Y, beta_hat, tau)
    h = np.empty(k)
    total, peak = 0.0, 0.0
    for j in range(k):
        h[j] = sign * f_meas[j] - mu * math.tanh(slope * eps[j])
        total += abs(eps[j])
        peak = max(peak, abs(eps[j]))
    for i in range(n):
        g = J[0, i] * h[0]
        for j in range(1, k):
            g += J[j, i] * h[j]
        tau[i] = tau[i] + g
    ordered.matvec_k(Ji, eps, w)
    return total, peak


@jit.kernel
def _adapt_kernel(beta_hat, Y, w, grad, dt_H, mu, dt_gamma, total, leak, box, lo, hi, mu_max, dt_sb, beta0):  # type: ignore[no-untyped-def]  # fmt: skip
    """The Euler step of (22) and (24) with leakages and box projection outside the dead-zone
    (``Braic._adapt``): grad (p,) receives Y^T w = Y^T J^-1 eps (common.ordered's order) and
    then the new beta_hat; returns the new mu_hat."""
    ordered.vecmat_k(w, Y, grad)
    for c in range(beta_hat.shape[0]):
        b = beta_hat[c] - grad[c] * dt_H[c]  # (22)
        if dt_sb != 0.0:
            b = b - dt_sb * (beta_hat[c] - beta0[c])  # its leakage
        grad[c] = min(max(b, lo[c]), hi[c]) if box else b
    mu_new = mu + dt_gamma * total - leak  # (24)
    if box:
        mu_new = min(mu_new, mu_max)
    return mu_new


@jit.kernel
def front_kernel(xf, J6, dJ6, rows, v, rx, rv, ra, x_int, P, R, JJ, Ji, S):  # type: ignore[no-untyped-def]
    """The part of ``Braic._step_compiled`` between the kinematics and the regressor calls, as
    ``RobotDynamics.kinematics`` (the task rows of ``frame_jacobians``' arrays, x' = J q'),
    ``task_inverse_kernel``, ``_surfaces_kernel`` and ``polarisation_kernel``.

    P: dt, eta1, eta2, eta3, sigma_min^2, sigma_min^4. Written: R (5, k) rows x, x', x~,
    int x~ dt, eps; JJ (2, k, n) J, J'; Ji (n, k); S (4, n) rows psi1, psi2, w1, w2. False
    (R, S unwritten) when the fast inverse refuses J.
    """
    J, Jd = JJ[0], JJ[1]
    k, n = J.shape
    for j in range(k):
        r = rows[j]
        R[0, j] = xf[r]
        for c in range(n):
            J[j, c] = J6[r, c]
            Jd[j, c] = dJ6[r, c]
    if not task_inverse_kernel(J, P[4], P[5], Ji):
        return False
    ordered.matvec_k(J, v, R[1])
    _surfaces_kernel(R[0], R[1], rx, rv, ra, x_int, Ji, Jd, P[0], P[1], P[2], P[3], R[2], R[3],
                     R[4], S[0], S[1])  # fmt: skip
    polarisation_kernel(v, S[1], S[2], S[3])
    return True


@jit.kernel
def back_kernel(Ya, Yb, v, Y, tau, beta_hat, JJ, Ji, eps, f_meas, w, beta, C, P, mu, slope, leak):  # type: ignore[no-untyped-def]  # fmt: skip
    """The part of ``Braic._step_compiled`` after the regressor calls: ``assemble_regressor_kernel``,
    ``_torque_kernel``, then ``_adapt_kernel`` (beta_hat into beta) unless the dead-zone holds;
    returns (mu_hat new, adapted).

    C (4, p): dt H, the box's lo and hi, beta_hat(0). P: the force sign, the number of inertial
    parameters, law 'robust' (the dead-zone's gate), dead_zone, dt gamma, box, mu_max, dt sigma_b.
    """
    assemble_regressor_kernel(Ya, Yb, v, int(P[1]), Y)
    total, peak = _torque_kernel(tau, Y, beta_hat, JJ[0], Ji, eps, f_meas, P[0], mu, slope, w)
    if P[2] != 0.0 and peak < P[3]:
        return mu, False
    mu_new = _adapt_kernel(beta_hat, Y, w, beta, C[0], mu, P[4], total, leak, P[5] != 0.0,
                           C[1], C[2], P[6], P[7], C[3])  # fmt: skip
    return mu_new, True
