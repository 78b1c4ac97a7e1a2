"""sim.metrics on hand-made signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.station import LAYOUT as CL
from sim.metrics import CONTACT_N, KEYS, attenuation_db, compute_metrics, contact_loss_from_touch
from slave_station.station import LAYOUT as SL

DT = 1e-3


def test_attenuation_of_two_sinusoids_is_their_amplitude_ratio():
    """hf parts of a + A cos(w t) and b + B cos(w t) (whole periods, above the cut): 20 log10(k_f A / B);
    the offsets and a linear drift are not hf. (Cosines: over whole periods they do not correlate
    with t, so the linear detrend leaves them whole.)"""
    t = np.arange(0, 4.0, DT)
    w = 2 * math.pi * 3.0
    f_env = 1.0 + 0.01 * t + 0.05 * np.cos(w * t)
    f_sur = 2.0 - 0.03 * t + 0.4 * np.cos(w * t)
    got = attenuation_db(2.0, f_env, f_sur, DT, f_cut=0.58)
    assert got == pytest.approx(20 * math.log10(2.0 * 0.05 / 0.4), abs=1e-4)
    # a component below the cut is ignored; one above it counts
    slow = 0.3 * np.cos(2 * math.pi * 0.25 * t)
    assert attenuation_db(2.0, f_env, f_sur + slow, DT, 0.58) == pytest.approx(got, abs=1e-4)
    fast = 0.3 * np.cos(2 * math.pi * 5.0 * t)  # 0.4 and 0.3 in quadrature: RMS x 5/4
    expected = 20 * math.log10(2.0 * 0.05 / 0.5)
    assert attenuation_db(2.0, f_env, f_sur + fast, DT, 0.58) == pytest.approx(expected, abs=1e-4)
    assert math.isnan(attenuation_db(2.0, f_env, np.zeros_like(t), DT, 0.58))


def test_contact_loss_from_touch_counts_touch_and_go_before_the_hold():
    t = np.arange(0, 10.0, DT)
    f = np.where(t >= 2.0, 1.0, 0.0)  # first touch at 2 s
    f[(t >= 3.0) & (t < 3.5)] = 0.0  # lifts off for 0.5 s
    f[(t >= 9.0)] = 0.0  # retract from 9 s (not counted: the window ends there)
    assert contact_loss_from_touch(t, f, 9.0) == pytest.approx(0.5 / 7.0, abs=2e-4)
    assert contact_loss_from_touch(t, f, 1.5) != contact_loss_from_touch(t, f, 1.5)  # NaN
    assert math.isnan(contact_loss_from_touch(t, f, None))
    f[(t >= 2.0) & (t < 2.2)] = CONTACT_N - 1e-6  # just under the threshold: not yet a touch
    assert contact_loss_from_touch(t, f, 9.0) == pytest.approx(0.5 / 6.8, abs=2e-4)


def _tables(n: int):
    c, s = np.zeros((n, CL.width)), np.zeros((n, SL.width))
    t = np.arange(n) * DT
    CL.get(c, "t")[:, 0] = t
    SL.get(s, "t")[:, 0] = t
    return t, c, s


def test_compute_metrics_new_keys_on_hand_made_tables():
    """A 3 mm master / 4 mm slave error spike in the first second (outside the >= 1 s maxima, inside
    the whole-run ones), a 0.5 mm error later; true forces with a known hf ratio, sensed ones with
    another, so the two hf figures differ by a known amount."""
    n = 12000
    t, c, s = _tables(n)
    spike = (t >= 0.2) & (t < 0.3)
    CL.get(c, "x_m")[spike, 0] = 3e-3
    SL.get(s, "x_s")[spike, 1] = 4e-3
    CL.get(c, "x_m")[t >= 5.0, 1] = 0.5e-3
    SL.get(s, "x_s")[t >= 5.0, 0] = 0.5e-3
    w = 2 * math.pi * 2.0  # above the cut of 70 bpm / 2
    f_env = np.where(t >= 2.0, 1.0 + 0.1 * np.cos(w * t), 0.0)
    f_env[(t >= 2.5) & (t < 3.0)] = 0.0  # touch-and-go before the hold
    SL.get(s, "f_env")[:, 0] = f_env
    CL.get(c, "f_sur")[:, 0] = 2.0 + 0.02 * np.cos(w * t)  # sensed: 20 log10(2 0.1 / 0.02) = 20 dB
    f_sur_true = 2.0 + 0.2 * np.cos(w * t)  # true: 20 log10(2 * 0.1 / 0.2) = 0 dB
    m = compute_metrics(
        "hand", 70.0, 2.0, c, s, (4.0, 10.0), 1.0, DT,
        contact_fx_true=f_env, f_sur_x_true=f_sur_true,
    )  # fmt: skip
    assert tuple(m) == KEYS
    assert m["tracking_error_master_max_mm"] == pytest.approx(0.5)
    assert m["tracking_error_master_max_all_mm"] == pytest.approx(3.0)
    assert m["tracking_error_slave_max_mm"] == pytest.approx(0.5)
    assert m["tracking_error_slave_max_all_mm"] == pytest.approx(4.0)
    assert m["contact_loss_fraction"] == 0.0
    assert m["contact_loss_fraction_from_touch"] == pytest.approx(0.5 / 8.0, abs=2e-4)
    assert m["hf_attenuation_db"] == pytest.approx(20.0, abs=1e-4)
    assert m["hf_attenuation_true_db"] == pytest.approx(0.0, abs=1e-4)
    no_truth = compute_metrics("hand", 70.0, 2.0, c, s, (4.0, 10.0), 1.0, DT)
    assert no_truth["hf_attenuation_true_db"] is None  # a live run has no plant truth
    assert {k: v for k, v in no_truth.items() if k != "hf_attenuation_true_db"} == {
        k: v for k, v in m.items() if k != "hf_attenuation_true_db"
    }
