"""StalenessFilter: age on arrival without synchronised clocks."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.wire import StalenessFilter, WireError


@given(offset=st.floats(-1e6, 1e6), latency=st.floats(0.0, 0.01))
def test_steady_stream_is_accepted_whatever_the_clock_offset(offset, latency):
    f = StalenessFilter(0.05)
    for k in range(50):
        t_send = k * 1e-3
        assert f.check(t_send, t_send + offset + latency) <= 1e-6 + 1e-9 * abs(offset)


def test_a_sample_held_longer_than_the_timeout_is_rejected():
    f = StalenessFilter(0.05)
    offset = 1234.5  # another host's clock
    for k in range(10):
        f.check(k * 1e-3, k * 1e-3 + offset + 0.0005)
    assert f.check(0.020, 0.020 + offset + 0.0005 + 0.049) == pytest.approx(0.049)
    with pytest.raises(WireError) as ei:
        f.check(0.021, 0.021 + offset + 0.0005 + 1.5)  # 1.5 s in a router queue
    assert ei.value.reason == "stale"
    f.reset()  # the peer restarted with a new clock epoch
    assert f.check(5.0, 5.0 - 77.0) == 0.0


def test_bad_timeout():
    with pytest.raises(ValueError):
        StalenessFilter(0.0)
