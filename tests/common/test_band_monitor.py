"""Band monitor (common.band_monitor) on the estimator's output for simulated hearts, and its
advice against what `bht tune --design` gives."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from bht import tune
from common.band_monitor import BandMonitor, BandMonitorParams, advised_band, advised_design
from common.config import PRESETS, HeartBand
from common.heart_rate import HeartRateEstimator
from sim.heart import HeartConfig, HeartMotion

DT = 1e-3
TABLE1 = PRESETS["table1"]  # band 60-100 bpm


def _monitor(heart: HeartMotion, t_end: float) -> dict[str, np.ndarray]:
    t = np.arange(0.0, t_end, DT)
    f = 0.9 + 100.0 * heart.sample(t)[0] + 0.005 * np.random.default_rng(0).standard_normal(t.size)
    est, mon = HeartRateEstimator(), BandMonitor(BandMonitorParams(TABLE1.heart_band))
    se, sm = est.initial_state(), mon.initial_state()
    warn, worst = np.zeros(t.size, bool), np.full(t.size, np.nan)
    for i, fi in enumerate(f.tolist()):
        se = est.step(se, fi)
        sm = mon.step(sm, se.bpm, se.valid)
        warn[i], worst[i] = sm.warning, sm.worst_bpm
    truth = np.array([heart.rate_bpm_at(x) for x in t.tolist()])
    return {"t": t, "warn": warn, "worst": worst, "truth": truth, "events": np.array(sm.events)}


def test_70_to_150_bpm_warns_within_10_s_of_leaving_the_band() -> None:
    sched = ((0.0, 70.0), (15.0, 70.0), (35.0, 150.0))
    r = _monitor(HeartMotion(HeartConfig(rate_schedule=sched), 0), 50.0)
    t_leave = r["t"][np.flatnonzero(r["truth"] > 100.0)[0]]
    t_warn = r["t"][np.flatnonzero(r["warn"])[0]]
    print(f"\nleft the band at {t_leave:.2f} s, warned at {t_warn:.2f} s")
    assert t_leave < t_warn <= t_leave + 10.0
    assert r["warn"][r["t"] >= t_warn].all() and int(r["events"]) == 1  # latched, once
    assert r["worst"][-1] == pytest.approx(150.0, abs=3.0)


@pytest.mark.parametrize(
    "cfg",
    [HeartConfig(pvc_fraction=0.1), HeartConfig(rate_bpm=80.0, af_cv=0.2), HeartConfig()],
    ids=["pvc", "af", "sinus"],
)
def test_no_false_alarm_while_the_mean_rate_is_in_the_band(cfg: HeartConfig) -> None:
    r = _monitor(HeartMotion(cfg, 1), 90.0)
    assert not r["warn"].any()


def test_rate_limited_and_held() -> None:
    """Out of the band 40 % of the time (the median stays in) never confirms; a raised warning
    lasts at least hold_s and clears only after clear_s inside; no estimate freezes it."""
    mon = BandMonitor(BandMonitorParams(HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0)))
    s = mon.initial_state()
    for i in range(40_000):
        s = mon.step(s, 120.0 if i % 1000 < 400 else 80.0, True)
    assert not s.warning and s.events == 0
    for _ in range(6_000):  # the median crosses after half the 6 s window, then 2 s to confirm
        s = mon.step(s, 120.0, True)
    assert s.warning and s.events == 1
    for _ in range(20_000):
        s = mon.step(s, float("nan"), False)
    assert s.warning  # no estimate: neither raised nor cleared
    for _ in range(7_000):  # the median back in after ~half the window, then clear_s = 5 s
        s = mon.step(s, 80.0, True)
    assert s.warning
    for _ in range(2_000):
        s = mon.step(s, 80.0, True)
    assert not s.warning


def test_advice_is_what_bht_tune_design_gives() -> None:
    band = advised_band(TABLE1.heart_band, 150.0)
    assert (band.hr_min_bpm, band.hr_max_bpm) == (60.0, 160.0)
    p = argparse.ArgumentParser()
    tune.add_arguments(p)
    k_s, k_m = TABLE1.slave.impedance.k[0], TABLE1.master.impedance.k[0]
    argv = ["--design", "--hr-min", "60", "--hr-max", "160", "--ks", str(k_s), "--km", str(k_m),
            "--kp", str(TABLE1.scaling.k_p), "--kf", str(TABLE1.scaling.k_f)]  # fmt: skip
    from_cli = tune._config(p.parse_args(argv))
    assert advised_design(TABLE1, 150.0) == from_cli
    # and it meets the Sec. 3.2 guideline for the new band: omega_ns = 10 omega_HB,max
    imp = from_cli.slave.impedance
    assert np.sqrt(imp.k[0] / imp.m[0]) == pytest.approx(10 * 2 * np.pi * 160 / 60, rel=1e-9)


def test_advised_band_below_and_inside() -> None:
    b = advised_band(HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0), 42.0)
    assert (b.hr_min_bpm, b.hr_max_bpm) == (30.0, 100.0)
    b = advised_band(HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0), 80.0)
    assert (b.hr_min_bpm, b.hr_max_bpm) == (60.0, 100.0)
