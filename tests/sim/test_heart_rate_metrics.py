"""sim.metrics.heart_rate_metrics on hand-built tables (values computed by hand), and one short
closed-loop run of table1 with the estimator in the slave station."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.station import LAYOUT as CL
from sim.lockstep import TRUTH_FIELDS, run
from sim.metrics import heart_rate_metrics
from sim.scenario import load_config
from slave_station.station import LAYOUT as SL

DT = 1e-3


def _table(err: float) -> tuple[np.ndarray, np.ndarray]:
    """30 s; contact from 2 s; an estimate (truth + err) from 4 s; truth 70 bpm."""
    t = np.arange(0.0, 30.0, DT)
    tab = np.zeros((t.size, SL.width))
    SL.get(tab, "t")[:, 0] = t
    SL.get(tab, "f_env")[:, 0] = np.where(t >= 2.0, 1.0, 0.0)
    valid = t >= 4.0
    SL.get(tab, "hr_valid")[:, 0] = valid
    SL.get(tab, "hr_est")[:, 0] = np.where(valid, 70.0 + err, np.nan)
    return tab, np.full(t.size, 70.0)


def test_error_and_convergence_by_hand() -> None:
    tab, truth = _table(2.0)
    m = heart_rate_metrics(tab, truth, DT)
    assert m["heart_rate_est_error_bpm"] == pytest.approx(2.0)  # RMS of a constant 2 bpm
    assert m["heart_rate_est_converge_s"] == pytest.approx(2.0)  # valid from 4 s, contact at 2 s


def test_never_converges_when_off_by_more_than_the_tolerance() -> None:
    tab, truth = _table(5.0)
    m = heart_rate_metrics(tab, truth, DT)
    assert m["heart_rate_est_error_bpm"] == pytest.approx(5.0)
    assert math.isnan(m["heart_rate_est_converge_s"])


def test_without_truth_or_contact_all_nan() -> None:
    tab, truth = _table(0.0)
    assert all(math.isnan(v) for v in heart_rate_metrics(tab, None, DT).values())
    SL.get(tab, "f_env")[:, 0] = 0.0
    assert all(math.isnan(v) for v in heart_rate_metrics(tab, truth, DT).values())


@pytest.mark.slow
def test_closed_loop_table1_estimate() -> None:
    """table1 for 22 s: contact from ~6 s, so 10 s after contact the estimate is within 3 bpm;
    before contact (free motion) there is no estimate."""
    r = run(load_config("table1", ["duration_s=22"]))
    m = r.metrics(realtime_factor=0.0)
    print(f"\ntable1 22 s: {m['heart_rate_est_error_bpm']} bpm, {m['heart_rate_est_converge_s']} s")
    assert m["heart_rate_est_error_bpm"] <= 3.0
    assert m["heart_rate_est_converge_s"] is not None
    t = SL.get(r.slave, "t")[:, 0]
    f = SL.get(r.slave, "f_env")[:, 0]
    first_contact = t[np.flatnonzero(f >= 0.05)[0]]
    assert not SL.get(r.slave, "hr_valid")[t < first_contact, 0].any()
    truth = r.truth[:, TRUTH_FIELDS.index("heart_rate_bpm")]
    assert np.all(truth == 70.0)
    # the console shows the slave's estimate (kind 5 on bht/<session>/slave/heart_rate, sent
    # every 250 ticks, seen one tick later and held): console row i holds the slave's at the
    # last multiple of 250 before i
    shown = CL.get(r.console, "hr_est")[:, 0]
    sent = np.where(
        SL.get(r.slave, "hr_valid")[:, 0] > 0.5, SL.get(r.slave, "hr_est")[:, 0], np.nan
    )
    i = np.arange(1, len(shown))
    k = 250 * ((i - 1) // 250)
    np.testing.assert_array_equal(shown[i], sent[k])
    assert np.isfinite(shown).sum() > 0.4 * len(shown)
