"""Property tests over station inputs: whatever a device or the link delivers, a step never raises,
never outputs a non-finite or over-limit torque, and any non-finite input ends in FAULT with zero
torque (which only reset() leaves)."""

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from common.config import PRESETS
from common.devices import Reading
from common.messages import MasterSample, OperatingState, SlaveSample
from console.station import ConsoleStation
from sim.robots import MASTER, SLAVE
from sim.scenario import master_dynamics, slave_dynamics
from slave_station.station import SlaveStation

MD, SD = master_dynamics(), slave_dynamics()
CFG = PRESETS["table1"]
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
sane = st.floats(min_value=-2.0, max_value=2.0)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def vec(n, elements):
    return st.lists(elements, min_size=n, max_size=n).map(np.array)


def new_slave():
    return SlaveStation(CFG, SD, SD.parameters(), 1e-3, SD.task_position(SLAVE.home_qpos))


def new_console():
    return ConsoleStation(CFG, MD, MD.parameters(), 1e-3, MD.task_position(MASTER.home_qpos))


def _check(station, tau, inputs_finite):
    assert tau.shape == (station.dyn.n,)
    assert np.all(np.isfinite(tau))
    assert np.max(np.abs(tau)) <= station.safety.tau_max + 1e-9
    if not inputs_finite:
        assert station.state == OperatingState.FAULT and np.all(tau == 0.0)
    # the adaptation memory is never corrupted, whatever came in
    assert np.all(np.isfinite(station.ctrl_state.beta_hat)) and np.isfinite(
        station.ctrl_state.mu_hat
    )


@SETTINGS
@given(
    q=vec(2, st.one_of(sane, floats)),
    v=vec(2, st.one_of(sane, floats)),
    f=vec(2, st.one_of(sane, floats)),
    mx=vec(3, st.one_of(sane, floats)),
    state=st.sampled_from(list(OperatingState)),
    seq=st.integers(0, 2**32),
)
# found by this test: an infinite master position reached the adaptation memory (beta_hat NaN),
# since the slave committed BRAIC's new state before checking it (the console checked first)
@example(q=np.zeros(2), v=np.zeros(2), f=np.zeros(2), mx=np.array([0.0, np.inf, 0.0]),
         state=OperatingState.ENGAGED, seq=0)  # fmt: skip
def test_slave_step_is_total(q, v, f, mx, state, seq):
    s = new_slave()
    master = MasterSample(seq, 0.0, state, mx, np.zeros(3), np.zeros(3))
    tau, sample, row = s.step(0.0, Reading(0.0, q, v, f), master)
    _check(s, tau, bool(np.all(np.isfinite(np.r_[q, v, f]))))
    tau2, _, _ = s.step(
        0.001, Reading(0.001, np.array(SLAVE.home_qpos), np.zeros(2), np.zeros(2)), None
    )
    assert np.all(np.isfinite(tau2))
    if s.state == OperatingState.FAULT:
        assert np.all(tau2 == 0.0)  # FAULT is sticky


@SETTINGS
@given(
    q=vec(3, st.one_of(sane, floats)),
    v=vec(3, st.one_of(sane, floats)),
    f=vec(3, st.one_of(sane, floats)),
    fe=vec(3, st.one_of(sane, floats)),
    state=st.sampled_from(list(OperatingState)),
)
def test_console_step_is_total(q, v, f, fe, state):
    c = new_console()
    slave = SlaveSample(1, 0.0, state, fe, np.zeros(3), np.zeros(3))
    tau, sample, row = c.step(0.0, Reading(0.0, q, v, f), slave)
    _check(c, tau, bool(np.all(np.isfinite(np.r_[q, v, f, fe]))))


def test_reset_leaves_fault_and_requires_a_new_engage():
    s = new_slave()
    home = np.array(SLAVE.home_qpos)
    s.step(0.0, Reading(0.0, home, np.zeros(2), np.array([np.nan, 0.0])), None)
    assert s.state == OperatingState.FAULT
    s.reset()
    assert s.state == OperatingState.ENABLED
    engaged = MasterSample(1, 0.0, OperatingState.ENGAGED, np.zeros(3), np.zeros(3), np.zeros(3))
    s.step(0.001, Reading(0.001, home, np.zeros(2), np.zeros(2)), engaged)
    assert s.state == OperatingState.ENABLED  # an ENGAGED console is not enough after a fault
    paused = MasterSample(2, 0.0, OperatingState.PAUSED, np.zeros(3), np.zeros(3), np.zeros(3))
    s.step(0.002, Reading(0.002, home, np.zeros(2), np.zeros(2)), paused)
    s.step(
        0.003,
        Reading(0.003, home, np.zeros(2), np.zeros(2)),
        MasterSample(3, 0.0, OperatingState.ENGAGED, np.zeros(3), np.zeros(3), np.zeros(3)),
    )
    assert s.state == OperatingState.ENGAGED  # the console cycled: an explicit re-engage
