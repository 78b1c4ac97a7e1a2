"""The damper limit of common.loop_limits: the closed form without filter or delay, and a
time-domain run of a free mass through the lab driver's own velocity estimator and delay line."""

import numpy as np
import pytest

from common.loop_limits import damper_limit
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
