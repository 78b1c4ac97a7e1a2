"""The slave station (slave_station/station.py) on its own, one step at a time: the same two
kinds of test as tests/console/test_station.py (whose docstring says how they check), a property
test that any input ends in a finite, bounded torque or a FAULT that only reset() leaves, and each
telemetry field against a value obtained another way; plus the reset rule after a fault."""

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from common.devices import Reading
from common.messages import MasterSample, OperatingState
from sim.robots import SLAVE
from slave_station.station import LAYOUT as SLAVE_LAYOUT
from slave_station.station import SlaveStation
from tests.station_checks import (
    CFG,
    DT,
    SD,
    SETTINGS,
    any_vec,
    capture,
    check_fields,
    check_total,
)


def new_slave():
    return SlaveStation(CFG, SD, SD.parameters(), DT, SD.task_position(SLAVE.home_qpos))


@SETTINGS
@given(
    q=any_vec(2),
    v=any_vec(2),
    f=any_vec(2),
    mx=any_vec(3),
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
    check_total(s, tau, bool(np.all(np.isfinite(np.r_[q, v, f]))))
    tau2, _, _ = s.step(
        0.001, Reading(0.001, np.array(SLAVE.home_qpos), np.zeros(2), np.zeros(2)), None
    )
    assert np.all(np.isfinite(tau2))
    if s.state == OperatingState.FAULT:
        assert np.all(tau2 == 0.0)  # FAULT is sticky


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


@pytest.mark.parametrize("engaged", [True, False])
def test_slave_row_fields_hold_what_they_name(engaged):
    registration = SD.task_position(SLAVE.home_qpos)
    s = SlaveStation(CFG, SD, SD.parameters(), DT, registration, passivity="tdpa")
    seen = capture(s.braic)
    q = np.array(SLAVE.home_qpos) + np.array([0.04, -0.06])
    v = np.array([0.13, -0.21])
    f_env = np.array([0.6, -0.45])
    state = OperatingState.ENGAGED if engaged else OperatingState.PAUSED
    x_m = np.array([0.003, -0.002, 0.001])
    t, t_send = 0.020, 0.0188
    v_m = np.array([0.01, -0.02, 0.0])
    master = MasterSample(3, t_send, state, x_m, v_m, np.zeros(3))  # E_in^M = 0
    # the trocar compensation is off, so nothing but the row reads f_fric: a value of its own
    # there lets a swap with tdpa_drift (zero while paused) show
    s._f_fric = np.array([0.07, -0.03])
    tau, _, row = s.step(t, Reading(t, q, v, f_env), master)
    # the slave port (common.passivity) has no energy from the master, so while engaged its
    # controller takes all of the power k_f f_env . v_m away: beta = P / |F|^2, and the drift
    # is the velocity it removed, integrated over one tick
    F = CFG.scaling.k_f * f_env
    p_out = float(F @ v_m[:2]) if engaged else 0.0
    beta = p_out / float(F @ F)

    out, ref = seen["out"], seen["ref"]
    check_fields(
        SLAVE_LAYOUT,
        row,
        {
            "t": t,
            "x_s": SD.task_position(q),
            "v_s": SD.jacobian(q) @ v,
            "x_imp_s": ref.x,  # Eq. (8)'s response on the reference: what BRAIC tracks
            "kp_x_m": s._target,
            "f_env": f_env,
            "eps_s": out.eps,
            "mu_s": s.ctrl_state.mu_hat,
            "tau_s": tau,
            "latency": t - t_send,
            "master_age": 0.0,
            "state": int(s.state),
            "link_ok": 1.0,
            "alarm": float(np.linalg.norm(f_env) > s.safety.f_env_alarm_n),
            "hr_est": float("nan"),  # one tick of contact: no estimate yet
            "hr_valid": 0.0,
            "hr_band_warning": 0.0,
            "f_fric": s._f_fric,  # as set above (tests/common/test_trocar.py computes it)
            "tdpa_e_in": 0.0,
            "tdpa_e_out": 0.0,
            "tdpa_w": 0.0,
            "tdpa_diss": p_out * DT,
            "tdpa_beta": beta,
            "tdpa_drift": -DT * beta * F,
        },
    )
