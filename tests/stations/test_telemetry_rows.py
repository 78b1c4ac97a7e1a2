"""Each field of a station's telemetry row holds what its name says.

The stations fill their row by position, in LAYOUT's order, in one assignment (it is cheaper than
per-field slices). A change of width fails loudly there; two swapped fields of the same width
would not. Here every field is checked against a value obtained another way: forward kinematics
and the Jacobian from Pinocchio for positions and velocities, the inputs for forces, the
controller's own output (captured at the call) for eps, the station's state for the rest. The
test also checks that fields of equal width hold different values, so a swap cannot pass.
"""

from itertools import combinations

import numpy as np
import pytest

from common.config import PRESETS
from common.devices import Reading
from common.messages import MasterSample, OperatingState, SlaveSample
from console.station import LAYOUT as CONSOLE_LAYOUT
from console.station import ConsoleStation
from sim.robots import MASTER, SLAVE
from sim.scenario import master_dynamics, slave_dynamics
from slave_station.station import LAYOUT as SLAVE_LAYOUT
from slave_station.station import SlaveStation

MD, SD = master_dynamics(), slave_dynamics()
CFG = PRESETS["table1"]
DT = 1e-3


def _capture(braic):
    """Wrap braic.step so that the test sees the reference it got and the output it gave."""
    seen = {}
    step = braic.step

    def spy(state, q, v, ref, f):
        new, out = step(state, q, v, ref, f)
        seen["ref"], seen["out"] = ref, out
        return new, out

    braic.step = spy
    return seen


def _check_fields(layout, row, expected):
    assert set(expected) == set(layout.names()), "every field is checked"
    for name, want in expected.items():
        got = layout.get(row, name)
        np.testing.assert_allclose(got, np.atleast_1d(want), rtol=1e-12, atol=1e-15, err_msg=name)
    # fields of one width hold different values: a swap of two of them would fail above
    for (a, wa), (b, wb) in combinations(layout.fields, 2):
        if wa == wb and wa > 1:
            assert not np.allclose(expected[a], expected[b]), (a, b)


def test_console_row_fields_hold_what_they_name():
    home = MD.task_position(MASTER.home_qpos)
    c = ConsoleStation(CFG, MD, MD.parameters(), DT, home)
    seen = _capture(c.braic)
    q = np.array(MASTER.home_qpos) + np.array([0.02, -0.03, 0.015])
    v = np.array([0.11, -0.07, 0.05])
    f_sur = np.array([0.4, -0.25, 0.1])
    f_env = np.array([0.9, 0.35, 0.0])
    t, t_send = 0.010, 0.0093
    slave = SlaveSample(7, t_send, OperatingState.ENGAGED, f_env, np.zeros(3), np.zeros(3))
    tau, _, row = c.step(t, Reading(t, q, v, f_sur), slave)
    assert c.state == OperatingState.ENGAGED

    out = seen["out"]
    _check_fields(
        CONSOLE_LAYOUT,
        row,
        {
            "t": t,
            "x_m": MD.task_position(q) - home,
            "v_m": MD.jacobian(q) @ v,
            "x_imp_m": c.imp_state.e,  # Eq. (9)'s response about home
            "f_sur": f_sur,
            "f_env": f_env,
            "kf_f_env": CFG.scaling.k_f * f_env,
            "eps_m": out.eps,
            "mu_m": c.ctrl_state.mu_hat,
            "tau_m": tau,
            "latency": t - t_send,
            "slave_age": 0.0,
            "state": int(OperatingState.ENGAGED),
            "link_ok": 1.0,
            "reflection": DT / c.safety.force_ramp_s,  # one step of the ramp from 0
        },
    )


@pytest.mark.parametrize("engaged", [True, False])
def test_slave_row_fields_hold_what_they_name(engaged):
    registration = SD.task_position(SLAVE.home_qpos)
    s = SlaveStation(CFG, SD, SD.parameters(), DT, registration)
    seen = _capture(s.braic)
    q = np.array(SLAVE.home_qpos) + np.array([0.04, -0.06])
    v = np.array([0.13, -0.21])
    f_env = np.array([0.6, -0.45])
    state = OperatingState.ENGAGED if engaged else OperatingState.PAUSED
    x_m = np.array([0.003, -0.002, 0.001])
    t, t_send = 0.020, 0.0188
    master = MasterSample(3, t_send, state, x_m, np.zeros(3), np.zeros(3))
    tau, _, row = s.step(t, Reading(t, q, v, f_env), master)

    out, ref = seen["out"], seen["ref"]
    _check_fields(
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
        },
    )
