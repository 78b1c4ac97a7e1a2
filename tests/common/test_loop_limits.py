"""common.loop_limits: the damper limit against the closed form without filter or delay and a
time-domain run of a free mass through the lab driver's own velocity estimator and delay line;
the BRAIC loop's margins against the damper limit, python-control's stability_margins on the
transfer function written out independently, and a time-domain run at 0.95x / 1.05x the gain
margin."""

import math

import control
import numpy as np
import pytest

from common.loop_limits import BraicPid, braic_margins, braic_pid, damper_limit
from sim.lab import TorqueDelay, VelocityEstimator

DT = 1e-3


def test_no_filter_no_delay_is_two_m_over_dt():
    for m in (0.0133, 0.155):
        assert damper_limit(m, DT) == pytest.approx(2 * m / DT, rel=2e-4)


def _ring(c, m, cutoff_hz, delay, ticks=4000):
    """|v| at the end of a free-mass run (exact ZOH) from v = 1 mm/s, through the driver's parts."""
    x, v = 0.0, 1e-3
    est = VelocityEstimator(cutoff_hz, DT, np.array([x]))
    line = TorqueDelay(delay, 1)
    for _ in range(ticks):
        u = line.push(np.array([-c * est.update(np.array([x]))[0]]))[0]
        x += v * DT + 0.5 * u / m * DT * DT
        v += u / m * DT
    return abs(v)


@pytest.mark.parametrize(
    "m,cutoff_hz,delay", [(0.0216, 200.0, 1), (0.155, 200.0, 1), (0.0216, 100.0, 2)]
)
def test_limit_separates_decay_from_growth_in_simulation(m, cutoff_hz, delay):
    c_max = damper_limit(m, DT, cutoff_hz, delay)
    assert c_max < 2 * m / DT  # filter and delay lower it
    assert _ring(0.95 * c_max, m, cutoff_hz, delay) < 1e-4
    assert _ring(1.05 * c_max, m, cutoff_hz, delay) > 1e-2


# ---- the whole BRAIC loop near eps = 0 (braic_margins) -------------------------------------
# The designs of docs/gains.md: (m_hat, plant m, eta1, eta2, eta3, K), the light task directions.
SLAVE_LAB = (0.123, 0.155, 60.0, 900.0, 60.0, 20.0)
MASTER_LAB = (0.0133, 0.0216, 30.0, 225.0, 30.0, 5.0)


def _margins(design, cutoff_hz, delay):
    m_hat, m, e1, e2, e3, k = design
    pid = braic_pid(m_hat, e1, e2, e3, k)
    return pid, braic_margins(pid, m, DT, cutoff_hz, delay)


@pytest.mark.parametrize("m,cutoff_hz,delay", [(0.0216, 200.0, 1), (0.155, 100.0, 2)])
def test_damper_alone_gain_margin_is_the_damper_limit(m, cutoff_hz, delay):
    """With P = I = 0 the loop is the damper of damper_limit, found there by eigenvalues of a
    state matrix: c times the frequency-domain gain margin equals that limit."""
    c = 3.0 * m / DT * 0.1
    g = braic_margins(BraicPid(D=c, P=0.0, I=0.0), m, DT, cutoff_hz, delay)
    assert c * g.gain_up == pytest.approx(damper_limit(m, DT, cutoff_hz, delay), rel=2e-3)


def _loop_tf(pid, m, cutoff_hz, delay):
    """The same L(z) as a python-control transfer function, polynomials written out here:
    L = dt (z + 1) N_C(z) / (2 m (z - 1)^3 (z - a) z^delay),
    N_C = D (1 - a)(z - 1)^2 + P dt (z - a)(z - 1) + I dt^2 z (z - a)."""
    a = math.exp(-2 * math.pi * cutoff_hz * DT)
    P = np.polynomial.polynomial
    zm1, zma = [-1.0, 1.0], [-a, 1.0]  # ascending coefficients
    nc = P.polyadd(
        P.polyadd(pid.D * (1 - a) * P.polymul(zm1, zm1), pid.P * DT * P.polymul(zma, zm1)),
        pid.I * DT**2 * P.polymul([0.0, 1.0], zma),
    )
    num = DT * P.polymul([1.0, 1.0], nc)
    den = 2 * m * P.polymul(P.polymul(P.polypow(zm1, 3), zma), [0.0] * delay + [1.0])
    return control.tf(num[::-1], den[::-1], DT)


@pytest.mark.parametrize("design", [SLAVE_LAB, MASTER_LAB])
@pytest.mark.parametrize("cutoff_hz,delay", [(200.0, 1), (100.0, 2)])
def test_margins_agree_with_python_control(design, cutoff_hz, delay):
    pid, g = _margins(design, cutoff_hz, delay)
    L = _loop_tf(pid, design[1], cutoff_hz, delay)
    gm, pm, _, _, wc, _ = control.stability_margins(L, returnall=True)
    gm, pm, wc = np.asarray(gm), np.asarray(pm), np.asarray(wc)
    assert g.gain_up == pytest.approx(gm[gm > 1].min(), rel=1e-3)
    assert g.gain_down == pytest.approx(gm[gm < 1].max(), rel=1e-3)
    i = np.argmin(pm)
    assert g.phase_deg == pytest.approx(pm[i], abs=0.05)
    assert g.crossover_rad_s == pytest.approx(wc[i], rel=1e-3)
    # stable as designed: every closed-loop pole inside the unit circle
    assert np.max(np.abs(control.poles(control.feedback(L, 1)))) < 1.0


def _pid_run(pid, gain, m, cutoff_hz, delay, ticks=4000):
    """max |x| over the last 500 ticks from a 1 mm offset: the PID of BraicPid times `gain` on
    a free mass (exact ZOH), through the lab driver's own velocity estimator and delay line."""
    x, v, s = 1e-3, 0.0, 0.0
    est = VelocityEstimator(cutoff_hz, DT, np.array([x]))
    line = TorqueDelay(delay, 1)
    tail = 0.0
    for k in range(ticks):
        v_hat = est.update(np.array([x]))[0]
        s += x * DT
        u = line.push(np.array([-gain * (pid.D * v_hat + pid.P * x + pid.I * s)]))[0]
        x += v * DT + 0.5 * u / m * DT * DT
        v += u / m * DT
        if k >= ticks - 500:
            tail = max(tail, abs(x))
    return tail


@pytest.mark.parametrize("design", [SLAVE_LAB, MASTER_LAB])
@pytest.mark.parametrize("cutoff_hz,delay", [(200.0, 1), (100.0, 2)])
def test_gain_margin_separates_decay_from_growth_in_simulation(design, cutoff_hz, delay):
    pid, g = _margins(design, cutoff_hz, delay)
    m = design[1]
    assert _pid_run(pid, 1.0, m, cutoff_hz, delay) < 1e-6
    assert _pid_run(pid, 0.95 * g.gain_up, m, cutoff_hz, delay) < 1e-4
    assert _pid_run(pid, 1.05 * g.gain_up, m, cutoff_hz, delay) > 1e-2
