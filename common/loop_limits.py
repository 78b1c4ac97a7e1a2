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

The second half takes the whole law near eps = 0 on one task direction (the PID of BraicPid:
the damper plus the eta_1, eta_2 position and integral terms) and gives its gain, phase and
delay margins in discrete time, with the same filter, delay and zero-order hold.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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


# ---------------------------------------------------------------------------------------------
# The whole BRAIC loop near eps = 0, one task direction: gain and phase margins
# ---------------------------------------------------------------------------------------------
class BraicPid(NamedTuple):
    """BRAIC near eps = 0 on one task direction as a PID on the tracking error x~ [N/m ...].

    With the model's mass m_hat in that direction, Eqs. (10)-(16) give the force
    m_hat (x_ref'' - eta3 eps) - K eps, x_ref'' = x_imp'' - eta1 x~' - eta2 x~, i.e. (reference
    at rest) u = -(D x~' + P x~ + I int x~ dt) with
    D = m_hat (eta1 + eta3) + K, P = m_hat eta2 + (m_hat eta3 + K) eta1, I = (m_hat eta3 + K) eta2,
    K = min(slope mu_hat, robust_gain_max), the linearised robust term of Eqs. (14)-(15).
    """

    D: float  # [N s/m], on the driver's velocity estimate
    P: float  # [N/m], on the encoder position
    I: float  # [N/(m s)], on the Euler sum of x~ dt (Braic.step's x_int)  # noqa: E741


class Margins(NamedTuple):
    """Stability margins of L(z) broken at the actuator (the torque line)."""

    gain_up: float  # factor by which the loop gain may grow [-] (inf: none found)
    gain_down: float  # factor below which it must not fall [-] (0: none; an integrator's)
    phase_deg: float  # phase margin at the gain crossover [deg]
    crossover_rad_s: float  # gain crossover |L| = 1 [rad/s]
    delay_s: float  # extra delay the loop tolerates: phase margin / crossover [s]


def braic_pid(m_hat: float, eta1: float, eta2: float, eta3: float, robust: float) -> BraicPid:
    """The PID of BraicPid from the model mass m_hat [kg], the gains and K = robust [N s/m]."""
    b = m_hat * eta3 + robust
    return BraicPid(D=m_hat * (eta1 + eta3) + robust, P=m_hat * eta2 + b * eta1, I=b * eta2)


def braic_open_loop(
    omega: np.ndarray, pid: BraicPid, m: float, dt: float, cutoff_hz: float | None, delay: int
) -> np.ndarray:
    """L(e^{j omega dt}) = z^-delay G(z) C(z), the loop broken at the actuator, (len(omega),).

    G(z) = dt^2 (z + 1) / (2 m (z - 1)^2): the free mass m [kg] under a zero-order-held force;
    C(z) = D H_v(z) + P + I dt / (1 - z^-1), with the driver's velocity estimate
    H_v(z) = (1 - a)(1 - z^-1) / (dt (1 - a z^-1)) (sim.lab.VelocityEstimator; a = 0 without
    filter) and the sum of Braic.step (x_int includes the current sample). delay: periods
    between the reading and the torque's zero-order hold (0 = the ideal plant, 1 = the lab).
    """
    a = 0.0 if cutoff_hz is None else math.exp(-2.0 * math.pi * cutoff_hz * dt)
    z = np.exp(1j * np.asarray(omega, dtype=float) * dt)
    zi = 1.0 / z
    G = dt * dt * (z + 1.0) / (2.0 * m * (z - 1.0) ** 2)
    Hv = (1.0 - a) * (1.0 - zi) / (dt * (1.0 - a * zi))
    C = pid.D * Hv + pid.P + pid.I * dt / (1.0 - zi)
    return zi**delay * G * C  # type: ignore[no-any-return]


def braic_margins(
    pid: BraicPid, m: float, dt: float, cutoff_hz: float | None, delay: int, n: int = 200_000
) -> Margins:
    """Gain (up and down), phase and delay margins of braic_open_loop on a log grid of n
    frequencies from 1e-2 rad/s to Nyquist, crossings refined by linear interpolation.

    Negative-real-axis crossings with |L| < 1 bound the gain from above, those with |L| > 1 (the
    integrator makes the loop conditionally stable) from below; the phase margin is the smallest
    over the |L| = 1 crossings, 180 deg + the phase of L taken in (-360, 0].
    """
    w = np.geomspace(1e-2, math.pi / dt * (1 - 1e-9), n)
    L = braic_open_loop(w, pid, m, dt, cutoff_hz, delay)
    up, down = math.inf, 0.0
    im = L.imag
    for i in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        s = im[i] / (im[i] - im[i + 1])
        re = L.real[i] + s * (L.real[i + 1] - L.real[i])
        if re < 0.0:
            g = 1.0 / -re
            if g > 1.0:
                up = min(up, g)
            else:
                down = max(down, g)
    mag = np.abs(L)
    pm, wc = math.inf, math.nan
    for i in np.nonzero(np.sign(mag[:-1] - 1.0) != np.sign(mag[1:] - 1.0))[0]:
        s = (mag[i] - 1.0) / (mag[i] - mag[i + 1])
        wi = w[i] + s * (w[i + 1] - w[i])
        Li = braic_open_loop(np.array([wi]), pid, m, dt, cutoff_hz, delay)[0]
        phase = math.degrees(math.atan2(Li.imag, Li.real)) % 360.0 - 360.0  # (-360, 0]
        if 180.0 + phase < pm:
            pm, wc = 180.0 + phase, wi
    delay_s = math.radians(pm) / wc if math.isfinite(pm) and wc > 0 else math.nan
    return Margins(up, down, pm, wc, delay_s)
