"""The console's fused step (ConsoleStation._step_fused) is the rest of its step as it was, bit
for bit: the same torque, sample, row and state after every period of a drawn sequence that
takes in link samples and their loss, garbage readings and samples, the dead-man switch, the
operator's commands, the workspace wall and BRAIC's hand-over to the SVD near a singularity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import jit
from common.messages import OperatingState, SlaveSample
from console.station import ConsoleStation
from sim.robots import MASTER
from tests.station_checks import CFG, DT, MD, SETTINGS
from tests.station_fused import EVENTS, garbage, pair, reading, same, same_state, start_impedance

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")
LONG = [HealthCheck.too_slow, HealthCheck.large_base_example]  # 30 periods of draws each
STATE = ("state", "reflection", "imp_state", "imp_out", "ctrl_state", "seq", "f_env",
         "link_losses", "presence_pauses", "presence")  # fmt: skip


def new_console():
    return ConsoleStation(CFG, MD, MD.parameters(), DT, MD.task_position(MASTER.home_qpos))


@settings(SETTINGS, max_examples=60, suppress_health_check=LONG)
@given(data=st.data())
def test_the_fused_console_step_is_its_step_bit_for_bit(data):
    f, p = pair(new_console)
    # x_imp_m from inside to beyond the +-9 cm box: the wall holds it there
    start_impedance(f, p, np.array(data.draw(st.lists(st.floats(-0.12, 0.12), min_size=3,
                                                      max_size=3))))  # fmt: skip
    if data.draw(st.booleans()):  # BRAIC's fast inverse refuses every J: its SVD step runs
        for s in (f, p):
            s.braic._front_p[4:] = 1e30
    q0, t = np.array(MASTER.home_qpos), 0.0
    for i in range(30):
        event = data.draw(st.sampled_from(EVENTS))
        t += 0.5 if event == "silence" else DT
        r = reading(data, t, q0, 3, 3, data.draw(st.sampled_from([None, True, True, False])))
        if event == "bad_reading":
            getattr(r, data.draw(st.sampled_from(["q", "v", "force"])))[
                data.draw(st.integers(0, 2))
            ] = data.draw(garbage)
        slave = None
        if event in ("sample", "bad_sample"):
            fe = np.array(data.draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)))
            if event == "bad_sample":
                fe[data.draw(st.integers(0, 2))] = data.draw(garbage)
            state = data.draw(st.sampled_from([OperatingState.ENGAGED, OperatingState.PAUSED]))
            slave = SlaveSample(i, t - 0.0012, state, fe, np.zeros(3), np.zeros(3))
        if event == "command":
            command = data.draw(st.sampled_from(["clutch", "engage", "reset"]))
            getattr(f, command)()
            getattr(p, command)()
        got, want = f.step(t, r, slave), p.step(t, r, slave)
        for name, a, b in zip(("tau", "sample", "row"), want, got, strict=True):
            same(a, b, f"period {i} ({event}): {name}")
        same_state(f, p, STATE)
