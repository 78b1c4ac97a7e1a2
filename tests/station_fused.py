"""What the fused-step tests of both stations share: a pair of one station, one on the fused step
(``_step_fused``: two kernels around the Pinocchio calls) and one on the rest of its step as it
was (BRAIC's own step and the safety kernels one by one), driven through the same hypothesis-
drawn sequence of readings, link samples and operator commands, and compared bit for bit after
every period: torque, sample, row and every piece of the station's state."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from common import jit
from common.devices import Reading
from common.impedance import ImpedanceState

# what may happen to a period, besides its reading: a link sample (fresh or with garbage in it),
# none, a long silence (the link times out), an operator command, a reading that is garbage
EVENTS = ("sample", "sample", "sample", "none", "silence", "bad_sample", "bad_reading",
          "command")  # fmt: skip


def pair(make):
    """(fused, unfused) stations from make(), on the compiled path."""
    with jit.using("compiled"):
        fused, plain = make(), make()
    assert fused._ops is not None
    plain._ops = None  # the step's rest as it was
    return fused, plain


def same(a, b, what):
    """a and b hold the same values bit for bit (NaN where the other has NaN)."""
    if isinstance(a, tuple):
        assert type(a) is type(b), what
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{what}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=what)
    elif isinstance(a, float) and a != a:
        assert b != b, what
    else:
        assert a == b, (what, a, b)


def same_state(f, p, fields):
    for name in fields:
        same(getattr(f, name), getattr(p, name), name)


def start_impedance(f, p, e0):
    """Both stations' Eq. (8)/(9) response starts at e0 (near or beyond the workspace wall)."""
    z = np.zeros_like(e0)
    f.imp_state = p.imp_state = ImpedanceState(e=e0, e_dot=z, u_prev=z, u_curr=z)


def reading(data, t, q0, n, k, presence=None):
    q = q0 + data.draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n).map(np.array))
    v = data.draw(st.lists(st.floats(-2.0, 2.0), min_size=n, max_size=n).map(np.array))
    f = data.draw(st.lists(st.floats(-6.0, 6.0), min_size=k, max_size=k).map(np.array))
    return Reading(t, q, v, f, presence)


garbage = st.sampled_from([np.nan, np.inf, -np.inf, 1e9])
