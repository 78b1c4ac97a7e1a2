"""The slave station's fused step (SlaveStation._step_fused) is the rest of its step as it was,
bit for bit: the same torque, sample, row and state after every period of a drawn sequence that
takes in the console's samples and their loss (hold, retraction), garbage readings and samples,
the reference's rate limit and workspace box, the force alarm, and BRAIC's hand-over to the SVD
near a singularity (the elbow almost straight)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import jit
from common.messages import MasterSample, OperatingState
from sim.robots import SLAVE
from slave_station.station import SlaveStation
from tests.station_checks import CFG, DT, SD, SETTINGS
from tests.station_fused import EVENTS, garbage, pair, reading, same, same_state, start_impedance

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")
LONG = [HealthCheck.too_slow, HealthCheck.large_base_example]  # 30 periods of draws each
STATE = ("state", "imp_state", "ctrl_state", "seq", "_target", "_held", "registration",
         "alarm", "alarm_events", "link_losses", "hr_state", "band_state")  # fmt: skip


def new_slave():
    return SlaveStation(CFG, SD, SD.parameters(), DT, SD.task_position(SLAVE.home_qpos))


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # NaN in x_m
@settings(SETTINGS, max_examples=60, suppress_health_check=LONG)
@given(data=st.data())
def test_the_fused_slave_step_is_its_step_bit_for_bit(data):
    f, p = pair(new_slave)
    start_impedance(f, p, np.array(data.draw(st.lists(st.floats(-0.01, 0.01), min_size=2,
                                                      max_size=2))))  # fmt: skip
    straight = data.draw(st.booleans())  # the elbow almost straight: J nearly singular
    q0 = np.array([0.5, 0.0]) if straight else np.array(SLAVE.home_qpos)
    t = 0.0
    for i in range(30):
        event = data.draw(st.sampled_from(EVENTS))
        t += 0.5 if event == "silence" else DT
        r = reading(data, t, q0, 2, 2)
        if straight:
            r.q[1] = data.draw(st.floats(-1e-4, 1e-4))
        if event == "bad_reading":
            getattr(r, data.draw(st.sampled_from(["q", "v", "force"])))[
                data.draw(st.integers(0, 1))
            ] = data.draw(garbage)
        master = None
        if event in ("sample", "bad_sample", "command"):
            # x_m up to 15 cm: beyond the workspace box and far beyond the rate limit
            x, v, a = (np.array(data.draw(st.lists(st.floats(-s, s), min_size=3, max_size=3)))
                       for s in (0.15, 0.5, 5.0))  # fmt: skip
            if event == "bad_sample":
                x[data.draw(st.integers(0, 1))] = data.draw(garbage)
            state = data.draw(st.sampled_from([OperatingState.ENGAGED, OperatingState.PAUSED]))
            master = MasterSample(i, t - 0.0012, state, x, v, a)
        if event == "command":
            f.reset()
            p.reset()
        got, want = f.step(t, r, master), p.step(t, r, master)
        for name, a, b in zip(("tau", "sample", "row"), want, got, strict=True):
            same(a, b, f"period {i} ({event}): {name}")
        same_state(f, p, STATE)
