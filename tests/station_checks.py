"""What the console's and the slave station's unit tests share: the robots' dynamics, the
table1 preset, hypothesis strategies for device and link inputs, and the invariants every step
must keep whatever it was given."""

from itertools import combinations

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from common.config import PRESETS
from common.messages import OperatingState
from sim.scenario import master_dynamics, slave_dynamics

MD, SD = master_dynamics(), slave_dynamics()
CFG = PRESETS["table1"]
DT = 1e-3
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
sane = st.floats(min_value=-2.0, max_value=2.0)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def vec(n, elements):
    return st.lists(elements, min_size=n, max_size=n).map(np.array)


def any_vec(n):
    """n floats, each sane or anything a float can be (NaN, inf, huge)."""
    return vec(n, st.one_of(sane, floats))


def check_total(station, tau, inputs_finite):
    """A step's torque is finite and within the limit; a non-finite input ends in FAULT with
    zero torque; the adaptation memory is never corrupted, whatever came in."""
    assert tau.shape == (station.dyn.n,)
    assert np.all(np.isfinite(tau))
    assert np.max(np.abs(tau)) <= station.safety.tau_max + 1e-9
    if not inputs_finite:
        assert station.state == OperatingState.FAULT and np.all(tau == 0.0)
    assert np.all(np.isfinite(station.ctrl_state.beta_hat)) and np.isfinite(
        station.ctrl_state.mu_hat
    )


def capture(braic):
    """Wrap braic.step so that the test sees the reference it got and the output it gave."""
    seen = {}
    step = braic.step

    def spy(state, q, v, ref, f):
        new, out = step(state, q, v, ref, f)
        seen["ref"], seen["out"] = ref, out
        return new, out

    braic.step = spy
    return seen


def check_fields(layout, row, expected):
    """Each field of a telemetry row holds the value obtained another way; fields of one width
    hold different values, so that a swap of two of them would fail."""
    assert set(expected) == set(layout.names()), "every field is checked"
    for name, want in expected.items():
        got = layout.get(row, name)
        np.testing.assert_allclose(got, np.atleast_1d(want), rtol=1e-12, atol=1e-15, err_msg=name)
    for (a, wa), (b, wb) in combinations(layout.fields, 2):
        if wa == wb and wa > 1:
            assert not np.allclose(expected[a], expected[b]), (a, b)
