"""Online identification of the trocar's friction f_fric on the slave's instrument (Sec. 6.5.2).

With the force sensor between the robot and the instrument (before the trocar), the slave
station's f_env is the tissue force plus the friction of the trocar on the shaft. Sec. 6.5.2:
"the identified friction force of trocar (f_fric) should be obtained and subtracted from the
measured slave force (f_env), and then the resulted force (f_env - f_fric) should be employed as
the pure slave-heart interaction force in the impedance models (8) and (9)".

Model: LuGre (Canudas de Wit et al., IEEE TAC 40:419, 1995) along the approach axis, v the
tool's velocity along it,

    g(v) = F_c + (F_s - F_c) exp(-(|v|/v_s)^delta),  z' = v - sigma0 |v| z / g(v),
    f_fric = sigma0 z + sigma1 z' + b v                                   (``lugre_force``)

whose steady sliding is the Stribeck curve, linear in theta for a given v_s and delta:

    f_fric(v) = theta . phi(v),   phi(v) = [sgn v, exp(-(|v|/v_s)^delta) sgn v, v]
    theta = [F_c, F_s - F_c, b]

theta is identified on that curve by recursive least squares (RLS, forgetting factor lambda):

    K = P phi / (lambda + phi' P phi),  theta += K (f - phi' theta),  P = (P - K phi' P) / lambda

on the axial force f and velocity v, both through the same first-order low-pass (``cutoff_hz``)
to take the encoder noise off v, while |v| >= v_min (the pre-sliding near reversals, which the
static model does not describe, is left out).

Free motion, from the start to the first contact: the instrument touches nothing but the
trocar, so the whole axial force is friction. The compensation then takes all of it out
(f_env - f_fric = 0 along the axis), so that Eq. (8) does not yield to the friction and the tool
slides smoothly with the master (with friction in Eq. (8) the compliant slave and the Stribeck
curve make a stick-slip oscillator, and stick-slip data do not fit a static curve). Contact is
where the force leaves what the identified friction allows: |f - f_fric(v)| while sliding, or
|f| beyond the break-away level F_c + (F_s - F_c) at rest (``prior_max_n`` before ``warmup_s``
of identified motion), above ``contact_residual_n`` for ``contact_s``. From then on the
identification stops and the compensation is the LuGre observer: z advanced every tick with the
driver's v (not the identification's low-passed one) and the identified g, f_fric from it with
the bristle damping sigma1 z'. The bristle stiffness sigma0 and damping sigma1 are not identified
(they need pre-sliding data a force sensor with the tissue on it cannot give apart): they are
configured values. sigma1 matters: at the heart's reversals the tool is in pre-sliding, where
the port's force is sigma0 z + sigma1 z' with z' ~ v; an observer without sigma1 leaves a
damping-like residual ~sigma1 v in f_env - f_fric, which Eq. (8) answers by moving the
reference, and the loop through BRAIC and the bristle spring chatters (~150 Hz, docs/trocar.md).
A static curve in place of the observer would switch sign with the encoder noise at rest and at
each reversal (+/- F_s of chatter). Free motion must visit both directions and a range of
speeds (the scenario ``trocar`` has the surgeon work the tool in and out before the approach,
as at insertion). Limitation: a tissue force below the break-away level, touched before any
motion, would count as friction until the tool moves.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common import ordered
from common.config import TrocarCompensation


class TrocarState(NamedTuple):
    """The identifier's memory (immutable; ``TrocarIdentifier.step`` returns a new one)."""

    theta: np.ndarray  # (3,) [F_c [N], F_s - F_c [N], b [N s/m]]
    P: np.ndarray  # (3, 3) RLS covariance
    v_lp: float  # low-passed velocity along the axis [m/s]
    f_lp: float  # low-passed force along the axis [N]
    moving_s: float  # identified motion so far [s]
    over_s: float  # how long the residual has been above contact_residual_n [s]
    identifying: bool  # False once contact was seen
    z: float = 0.0  # the observer's bristle deflection [m]


def lugre_level(theta: np.ndarray, v: float, v_s: float, delta: float) -> float:
    """g(v) = F_c + (F_s - F_c) exp(-(|v|/v_s)^delta) [N] (kept above 1 mN)."""
    return max(float(theta[0] + theta[1] * math.exp(-((abs(v) / v_s) ** delta))), 1e-3)


def lugre_advance(z: float, v: float, h: float, g: float, sigma0: float) -> float:
    """z after h [s] at constant v: z' = v - a z with a = sigma0 |v| / g is linear in z, so
    z(h) = z_ss + (z - z_ss) e^(-a h), z_ss = v / a: exact, stable for any stiffness."""
    a = sigma0 * abs(v) / g
    if a * h < 1e-12:
        return z + v * h
    z_ss = v / a
    return z_ss + (z - z_ss) * math.exp(-a * h)


def lugre_force(z: float, v: float, g: float, sigma0: float, sigma1: float, b: float) -> float:
    """f_fric = sigma0 z + sigma1 z' + b v [N], z' = v - sigma0 |v| z / g."""
    return sigma0 * z + sigma1 * (v - sigma0 * abs(v) * z / g) + b * v


class TrocarIdentifier:
    """RLS identification of theta and the compensation f_fric(v) (module doc)."""

    def __init__(self, cfg: TrocarCompensation, dt: float) -> None:
        self.cfg, self.dt = cfg, dt
        self.a = math.exp(-2.0 * math.pi * cfg.cutoff_hz * dt)  # low-pass pole

    def initial_state(self, theta0: np.ndarray | None = None) -> TrocarState:
        theta = np.zeros(3) if theta0 is None else np.asarray(theta0, dtype=float).copy()
        return TrocarState(theta, self.cfg.p0 * np.eye(3), 0.0, 0.0, 0.0, 0.0, True)

    def regressor(self, v: float) -> np.ndarray:
        """phi(v) (3,)."""
        c = self.cfg
        s = math.copysign(1.0, v) if v != 0.0 else 0.0
        return np.array([s, math.exp(-((abs(v) / c.stribeck_velocity) ** c.exponent)) * s, v])

    def friction(self, state: TrocarState, v: float) -> float:
        """The steady-sliding f_fric(v) [N] with the current estimate (the force of the shaft on
        the port)."""
        return ordered.dot(self.regressor(v), state.theta)

    def _level(self, state: TrocarState, v: float) -> float:
        return lugre_level(state.theta, v, self.cfg.stribeck_velocity, self.cfg.exponent)

    def observed(self, state: TrocarState, v: float) -> float:
        """The LuGre observer's f_fric [N] at the state's z and velocity v."""
        c = self.cfg
        g = self._level(state, v)
        return lugre_force(state.z, v, g, c.bristle_stiffness, c.bristle_damping, state.theta[2])

    def compensation(self, state: TrocarState, v: float, f: float) -> float:
        """What the station subtracts along the axis [N]: all of f in free motion, else the
        observer's f_fric."""
        return f if state.identifying else self.observed(state, v)

    def _excess(self, state: TrocarState, v_lp: float, f_lp: float) -> float:
        """How far the force is from what friction can give [N] (module doc)."""
        c = self.cfg
        if abs(v_lp) >= c.v_min:
            return abs(f_lp - self.friction(state, v_lp))
        th = state.theta
        bound = th[0] + th[1] if state.moving_s >= c.warmup_s else c.prior_max_n
        return max(0.0, abs(f_lp) - bound)

    def step(self, state: TrocarState, v: float, f: float) -> TrocarState:
        """One control period: v [m/s] and f [N] along the approach axis as sensed."""
        c, a, dt = self.cfg, self.a, self.dt
        z = lugre_advance(state.z, v, dt, self._level(state, v), c.bristle_stiffness)
        state = state._replace(z=z)
        v_lp = a * state.v_lp + (1.0 - a) * v
        f_lp = a * state.f_lp + (1.0 - a) * f
        if not state.identifying:
            return state._replace(v_lp=v_lp, f_lp=f_lp)
        warm = state.moving_s >= c.warmup_s
        over = state.over_s + dt if self._excess(state, v_lp, f_lp) > c.contact_residual_n else 0.0
        if over >= c.contact_s and (warm or abs(v_lp) < c.v_min):
            return state._replace(v_lp=v_lp, f_lp=f_lp, over_s=over, identifying=False)
        if abs(v_lp) < c.v_min:
            return state._replace(v_lp=v_lp, f_lp=f_lp, over_s=over)
        theta, P = rls_update(state.theta, state.P, self.regressor(v_lp), f_lp, c.forgetting)
        return TrocarState(theta, P, v_lp, f_lp, state.moving_s + dt, over, True, z)


def rls_update(
    theta: np.ndarray, P: np.ndarray, phi: np.ndarray, y: float, lam: float
) -> tuple[np.ndarray, np.ndarray]:
    """One recursive-least-squares step (module doc): new theta (p,) and P (p, p)."""
    Pphi = np.array(ordered.matvec(P, phi))  # products in common.ordered's order, not the BLAS's
    K = Pphi / (lam + ordered.dot(phi, Pphi))
    theta = theta + K * (y - ordered.dot(phi, theta))
    P = (P - np.outer(K, Pphi)) / lam
    return theta, 0.5 * (P + P.T)
