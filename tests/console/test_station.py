"""The console station (console/station.py) on its own, one step at a time.

Property tests over station inputs: whatever a device or the link delivers, a step never raises,
never outputs a non-finite or over-limit torque, and any non-finite input ends in FAULT with zero
torque (which only reset() leaves).

Each field of a station's telemetry row holds what its name says.

The stations fill their row by position, in LAYOUT's order, in one assignment (it is cheaper than
per-field slices). A change of width fails loudly there; two swapped fields of the same width
would not. Here every field is checked against a value obtained another way: forward kinematics
and the Jacobian from Pinocchio for positions and velocities, the inputs for forces, the
controller's own output (captured at the call) for eps, the station's state for the rest. The
test also checks that fields of equal width hold different values, so a swap cannot pass.
"""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common.devices import Reading
from common.messages import OperatingState, SlaveSample
from console.station import LAYOUT as CONSOLE_LAYOUT
from console.station import ConsoleStation
from sim.robots import MASTER
from tests.station_checks import (
    CFG,
    DT,
    MD,
    SETTINGS,
    any_vec,
    capture,
    check_fields,
    check_total,
)


def new_console():
    return ConsoleStation(CFG, MD, MD.parameters(), DT, MD.task_position(MASTER.home_qpos))


@SETTINGS
@given(
    q=any_vec(3),
    v=any_vec(3),
    f=any_vec(3),
    fe=any_vec(3),
    state=st.sampled_from(list(OperatingState)),
)
def test_console_step_is_total(q, v, f, fe, state):
    c = new_console()
    slave = SlaveSample(1, 0.0, state, fe, np.zeros(3), np.zeros(3))
    tau, sample, row = c.step(0.0, Reading(0.0, q, v, f), slave)
    check_total(c, tau, bool(np.all(np.isfinite(np.r_[q, v, f, fe]))))


def test_console_row_fields_hold_what_they_name():
    home = MD.task_position(MASTER.home_qpos)
    c = ConsoleStation(CFG, MD, MD.parameters(), DT, home, passivity="tdpa")
    seen = capture(c.braic)
    q = np.array(MASTER.home_qpos) + np.array([0.02, -0.03, 0.015])
    v = np.array([0.11, -0.07, 0.05])
    f_sur = np.array([0.4, -0.25, 0.1])
    f_env = np.array([0.9, 0.35, 0.0])
    t, t_send = 0.010, 0.0093
    slave = SlaveSample(7, t_send, OperatingState.ENGAGED, f_env, np.zeros(3), np.zeros(3), 0.01)
    tau, _, row = c.step(t, Reading(t, q, v, f_sur), slave)
    assert c.state == OperatingState.ENGAGED
    # the master port's power out of the link: the reflected force on the master times its
    # velocity, in x-y (common.passivity); 0.01 J received covers it, so nothing is corrected
    refl = DT / c.safety.force_ramp_s
    p_out = float(-CFG.scaling.k_f * refl * f_env[:2] @ (MD.jacobian(q) @ v)[:2])

    out = seen["out"]
    check_fields(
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
            "reflection": refl,  # one step of the ramp from 0
            "hr_est": float("nan"),  # no heart-rate message from the slave yet
            "hr_band_warning": 0.0,
            "tdpa_e_in": max(-p_out, 0.0) * DT,
            "tdpa_e_out": max(p_out, 0.0) * DT,
            "tdpa_w": 0.01 - max(p_out, 0.0) * DT,
            "tdpa_diss": 0.0,
            "tdpa_alpha": 0.0,
        },
    )
