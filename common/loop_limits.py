"""Discrete-time limits of a velocity feedback loop on the lab plant (issue 12, part 2 analysis).

Near eps = 0 the BRAIC control of Eqs. (12)-(13) acts as a damper on the handle: the robust term
mu_hat tanh(slope eps) has the small-signal slope slope * mu_hat (capped by robust_gain_max), and
M_x eta_3 eps adds to it. On a free mass m sampled at dt the damper is stable only below a limit
that the driver's velocity estimate and the actuation delay lower:

- the plant: m v' = u, u held constant over each period (zero-order hold), so
  v[k+1] = v[k] + u[k] dt / m and (x[k] - x[k-1]) / dt = (v[k] + v[k-1]) / 2;
- the driver's estimate (sim.lab.VelocityEstimator): v_hat[k] = a v_hat[k-1] + (1-a) (x[k]-x[k-1])/dt,
  a = exp(-2 pi f_c dt) (a = 0: the plain backward difference);
- the control u = -c v_hat, applied ``delay`` periods after the reading.

Without filter and delay the limit is the familiar c < 2 m / dt.
"""

from __future__ import annotations

import math

import numpy as np


def damper_loop_matrix(c: float, m: float, dt: float, a: float, delay: int) -> np.ndarray:
    """Closed-loop state matrix, state [v, v_prev, v_hat, u_1 .. u_delay] (u_1 acts next)."""
    n = 3 + delay
    A = np.zeros((n, n))
    v_hat = np.zeros(n)  # v_hat[k+1] as a function of the state at k
    v_hat[0] = v_hat[1] = 0.5 * (1.0 - a)
    v_hat[2] = a
    u_new = -c * v_hat
    u_now = u_new if delay == 0 else np.eye(n)[3]
    A[0, 0] = 1.0
    A[0] += u_now * dt / m
    A[1, 0] = 1.0
    A[2] = v_hat
    for i in range(delay - 1):
        A[3 + i, 4 + i] = 1.0
    if delay:
        A[3 + delay - 1] = u_new
    return A


def damper_limit(
    m: float, dt: float, cutoff_hz: float | None = None, delay: int = 0, c_hi: float | None = None
) -> float:
    """The largest damper c [N s/m] that keeps the loop above stable (spectral radius < 1), on a
    grid of 1e-4 of 2 m / dt; cutoff_hz None = no low-pass; c_hi: search bound (4 m / dt)."""
    a = 0.0 if cutoff_hz is None else math.exp(-2.0 * math.pi * cutoff_hz * dt)
    hi = 4.0 * m / dt if c_hi is None else c_hi
    step = 1e-4 * 2.0 * m / dt
    c = step
    while c < hi:
        if max(abs(np.linalg.eigvals(damper_loop_matrix(c, m, dt, a, delay)))) >= 1.0:
            return c - step
        c += step
    return hi
