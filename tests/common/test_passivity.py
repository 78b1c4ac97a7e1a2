"""The TDPA layer against hand-computed energies and, on random force/velocity sequences with
delay and loss, the passivity of the two-port recomputed from what the controllers let out."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.passivity import (
    DRIFT_KEEP_M,
    TAU_DRIFT_S,
    PortState,
    drift_flow,
    drift_step,
    keeps,
    port_step,
)

DT = 0.001
EPS = 1e-12


def test_slave_port_by_hand():
    # P = 2 N * 0.5 m/s = 1 W; 0.4 mJ available -> P' = 0.4 W, beta = 0.6 / 4, v' = 0.2 m/s
    s, o = port_step(PortState(e_peer=0.0004), [2.0], [0.5], None, DT, "flow")
    assert o.gain == pytest.approx(0.15)
    assert o.flow == pytest.approx([0.2]) and o.effort == [2.0]
    assert s.e_out == pytest.approx(0.0004) and s.e_diss == pytest.approx(0.0006)
    assert s.observed == pytest.approx(0.0)


def test_master_port_by_hand():
    # P = (-1 N)(-0.3 m/s) = 0.3 W out, nothing received: alpha = 0.3 / 0.09, F' = 0
    s, o = port_step(PortState(), [-1.0], [-0.3], None, DT, "effort")
    assert o.gain == pytest.approx(0.3 / 0.09) and o.effort == pytest.approx([0.0])
    assert s.e_out == 0.0 and s.e_diss == pytest.approx(0.0003)
    # the hand pushes against the force: 0.5 W into the channel, no correction
    s, o = port_step(s, [1.0], [-0.5], 0.002, DT, "effort")
    assert s.e_in == pytest.approx(0.0005) and o.gain == 0.0 and s.e_peer == 0.002
    # enough energy received: 0.3 W passes (0.3 mJ of the 2 mJ); an older E_in never lowers it
    s, o = port_step(s, [-1.0], [-0.3], 0.001, DT, "effort")
    assert o.gain == 0.0 and s.e_out == pytest.approx(0.0003) and s.e_peer == 0.002


def test_drift_compensation_returns_the_drift():
    delta = [0.01]
    for _ in range(3000):  # unhindered: delta decays geometrically, (1 - dt / tau) per tick
        v = drift_flow([0.0], delta)
        delta = drift_step(delta, [0.0], v, DT)
    assert delta[0] == pytest.approx(0.01 * (1 - DT / TAU_DRIFT_S) ** 3000, rel=1e-9)


vec = st.floats(-3.0, 3.0, allow_nan=False)
tick = st.tuples(vec, vec, vec, vec, st.booleans(), st.booleans())  # v_m(2), f_env(2), lost x2


@settings(max_examples=200, deadline=None)
@given(st.lists(tick, min_size=1, max_size=300), st.integers(1, 80), st.floats(0.1, 5.0),
       st.sampled_from([DRIFT_KEEP_M, 1e-3, float("inf")]))  # fmt: skip
def test_both_observers_stay_nonnegative_and_the_channel_is_passive(ticks, d, kf, keep_m):
    """Master velocity and tissue force at random; the channel delays both by d ticks and loses
    samples at random; the slave keeps its input energy while it drifts more than keep_m (inf:
    never); the energies are recomputed from the corrected outputs alone."""
    sm, ss = PortState(), PortState()
    to_s: list[tuple[list[float], float] | None] = [None] * d  # (v_m, E_in^M) in flight
    to_m: list[tuple[list[float], float] | None] = [None] * d  # (f_env, E_in^S)
    v_last, f_last, delta = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    p_m, p_s = [], []  # the powers the corrected outputs carry out of the channel
    for vx, vy, fx, fy, lost_m, lost_s in ticks:
        got = to_m.pop(0)
        if got is not None:
            f_last = got[0]
        f_m = [-kf * f for f in f_last]  # master port: the reflected force on the master
        v_m = [vx, vy]
        sm, om = port_step(sm, f_m, v_m, None if got is None else got[1], DT, "effort")
        p_m.append(sum(a * b for a, b in zip(om.effort, om.flow, strict=True)))
        to_s.append(None if lost_m else (v_m, sm.e_in))
        got = to_s.pop(0)
        if got is not None:
            v_last = got[0]
        f_s = [kf * fx, kf * fy]
        flow = drift_flow(v_last, delta)
        e_got = None if got is None else got[1]
        ss, os_ = port_step(ss, f_s, flow, e_got, DT, "flow", keeps(delta, keep_m))
        delta = drift_step(delta, v_last, os_.flow, DT)
        p_s.append(sum(a * b for a, b in zip(os_.effort, os_.flow, strict=True)))
        to_m.append(None if lost_s else ([fx, fy], ss.e_in))
        assert sm.observed >= -EPS and ss.observed >= -EPS
    e_out = DT * sum(max(p, 0.0) for p in p_m + p_s)
    e_in = DT * sum(max(-p, 0.0) for p in p_m + p_s)
    assert e_out <= e_in + EPS  # the delayed two-port gave out no more than it took in
    assert sm.e_out + ss.e_out == pytest.approx(e_out, abs=1e-9)
    assert sm.e_in + ss.e_in + ss.e_kept == pytest.approx(e_in, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(vec, vec, st.floats(0.0, 1e-3)), min_size=1, max_size=200),
       st.sampled_from(["effort", "flow"]))  # fmt: skip
def test_one_port_never_outputs_more_than_it_received(ticks, modify):
    """Whatever arrives from the peer (a rising E_in), output stays within it, each tick."""
    s, got = PortState(), 0.0
    for e, f, de in ticks:
        got += de
        s, o = port_step(s, [e], [f], got, DT, modify)
        assert s.e_out <= got + EPS and s.observed >= -EPS
        changed = o.flow if modify == "flow" else o.effort
        orig = f if modify == "flow" else e
        assert abs(changed[0] - orig) <= abs(orig) + EPS  # the correction never reverses more


def test_a_keeping_port_credits_its_own_input_and_reports_none_of_it():
    # the slave pulled back against 2 N at 0.5 m/s: 1 mJ enters at its port; kept, it is not sent
    s, o = port_step(PortState(), [2.0], [-0.5], None, DT, "flow", keep=True)
    assert s.e_kept == pytest.approx(0.001) and s.e_in == 0.0 and s.observed == pytest.approx(0.001)
    # then pressing in at 1 W: 1 mJ wanted, 1 mJ held, so it passes uncorrected
    s, o = port_step(s, [2.0], [0.5], None, DT, "flow")
    assert o.gain == 0.0 and s.e_out == pytest.approx(0.001) and s.observed == pytest.approx(0.0)
    # not keeping, the same input is reported to the peer and not credited here
    s, _ = port_step(PortState(), [2.0], [-0.5], None, DT, "flow")
    assert s.e_in == pytest.approx(0.001) and s.observed == 0.0


def test_the_slave_keeps_only_while_it_drifts():
    assert not keeps([0.0, 0.0]) and not keeps([DRIFT_KEEP_M * 0.99, 0.0])
    assert keeps([DRIFT_KEEP_M * 0.8, DRIFT_KEEP_M * 0.8])  # |delta| = 1.13 threshold
