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

from dataclasses import dataclass
from typing import Literal

import numpy as np

from common.config import Gains, per_axis
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput

Role = Literal["master", "slave"]


@dataclass(frozen=True)
class BraicState:
    """Controller memory: integral of x~, parameter estimate beta_hat, robust gain mu_hat."""

    x_int: np.ndarray  # (k,) int x~ dt [m s]
    beta_hat: np.ndarray  # (p,)
    mu_hat: float  # [N]


@dataclass(frozen=True)
class BraicOutput:
    """What one step computed (all for telemetry; tau goes to the motors)."""

    tau: np.ndarray  # (n,) joint torques [N m]
    eps: np.ndarray  # (k,) sliding surface [m/s]
    x: np.ndarray  # (k,) measured task position [m]
    x_dot: np.ndarray  # (k,) measured task velocity [m/s]
    x_tilde: np.ndarray  # (k,) x - x_imp [m]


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


class Braic:
    """BRAIC for one robot (role "master" uses Eq. 14, role "slave" Eq. 15)."""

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
            self._lo, self._hi = beta0 - half, beta0 + half
        else:
            self._H_eff = self._H
        return BraicState(x_int=np.zeros(self.dyn.k), beta_hat=beta0, mu_hat=float(ad.mu0))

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
        g = self.gains
        x, xd, J, Jd = self.dyn.kinematics(q, v)
        Jinv = self.dyn.task_inverse(J)  # (n, k)
        xt = x - ref.x
        xt_dot = xd - ref.v
        x_int = state.x_int + xt * self.dt
        eps = xt_dot + g.eta1 * xt + g.eta2 * x_int  # (10)
        xr_dot = ref.v - g.eta1 * xt - g.eta2 * x_int  # (11)
        xr_ddot = ref.a - g.eta1 * xt_dot - g.eta2 * xt
        psi2 = Jinv @ xr_dot  # (16)
        psi1 = Jinv @ (-g.eta3 * eps + xr_ddot - Jd @ psi2)  # (16)
        Y = self.dyn.regressor(q, v, psi1, psi2)  # (n, p), Eq. (7)
        s = np.tanh(self._slope(state.mu_hat) * eps)
        tau = Y @ state.beta_hat + J.T @ (self._force_sign * f_meas - state.mu_hat * s)  # (14)/(15)
        new = self._adapt(state, x_int, eps, Y, Jinv)
        return new, BraicOutput(tau=tau, eps=eps, x=x, x_dot=xd, x_tilde=xt)

    def _slope(self, mu_hat: float) -> float:
        """tanh slope; with robust_gain_max set, widened so that slope * mu_hat <= robust_gain_max.

        Near eps = 0 the robust term mu_hat tanh(slope eps) is a damper of slope * mu_hat [N s/m];
        sampled at dt on an effective mass m it is stable only while slope * mu_hat * dt < 2 m.
        As mu_hat grows (law 24) the boundary layer therefore widens instead of destabilising a
        light arm; with robust_gain_max = None the paper's fixed slope is used.
        """
        g = self.gains
        if g.robust_gain_max is None or mu_hat <= 0.0:
            return g.tanh_slope
        return min(g.tanh_slope, g.robust_gain_max / mu_hat)

    def _adapt(
        self, state: BraicState, x_int: np.ndarray, eps: np.ndarray, Y: np.ndarray, Jinv: np.ndarray
    ) -> BraicState:
        """Euler step of (22) and (24), with dead-zone and projection when law = 'robust'."""
        ad = self.gains.adaptation
        if self._robust and float(np.max(np.abs(eps))) < ad.dead_zone:
            return BraicState(x_int=x_int, beta_hat=state.beta_hat, mu_hat=state.mu_hat)
        beta = state.beta_hat - self.dt * self._H_eff * (Y.T @ (Jinv @ eps))  # (22)
        mu = state.mu_hat + self.dt * ad.gamma * float(np.sum(np.abs(eps)))  # (24)
        if self._robust and self._lo is not None and self._hi is not None:
            beta = np.clip(beta, self._lo, self._hi)
            mu = min(mu, ad.mu_max)
        return BraicState(x_int=x_int, beta_hat=beta, mu_hat=mu)
