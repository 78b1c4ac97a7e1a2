"""Tuning rules of Sec. 3.2-3.3 against the paper's tables and hand-computed values."""

import math

import pytest

from common.config import PRESETS, HeartBand
from common.design import assess, design, impedance_from


def rules(a):
    return {r.name: r.ok for r in a.rules}


def test_table1_values_and_rules():
    a = assess(PRESETS["table1"], HeartBand(hr_min_bpm=60, hr_max_bpm=100))
    # hand computation: sqrt(100/0.04) = 50, 2.8/(2 sqrt(4)) = 0.7, sqrt(4/16) = 0.5, 11.2/(2*8) = 0.7
    assert a["slave"].omega_n == pytest.approx(50.0)
    assert a["slave"].zeta == pytest.approx(0.7)
    assert a["master"].omega_n == pytest.approx(0.5)
    assert a["master"].zeta == pytest.approx(0.7)
    assert a["slave"].ok and a["master"].ok


def test_slave_sluggish_fails_the_slave_bandwidth_rule():
    a = assess(PRESETS["slave-sluggish"])
    assert a["slave"].omega_n == pytest.approx(2.0)
    assert rules(a["slave"])["slave_bandwidth"] is False
    assert a["master"].ok


def test_master_soft_passes_filtering_but_is_flagged_for_hf_response():
    a = assess(PRESETS["master-soft"])
    r = rules(a["master"])
    assert a["master"].omega_n == pytest.approx(0.5)
    assert r["master_filtering"] is True
    assert r["master_hf_response"] is False
    # the paper's trade-off figure k_f F / k_m for F = 1 N: 2 m/N (vs 0.5 for Table 1)
    detail = next(x.detail for x in a["master"].rules if x.name == "master_hf_response")
    assert "2000 mm" in detail


def test_table2_damping_as_printed_is_flagged():
    """Table 2 prints c_s = 0.467, i.e. zeta_s = 0.467 / (2 sqrt(0.011 * 100)) = 0.223, not 0.7."""
    a = assess(PRESETS["table2"])
    assert a["slave"].zeta == pytest.approx(0.467 / (2 * math.sqrt(1.1)))
    assert rules(a["slave"])["slave_damping"] is False
    assert rules(a["slave"])["slave_bandwidth"] is True


def test_impedance_from_inverts_the_definitions():
    imp = impedance_from(k=100.0, zeta=0.7, omega_n=50.0)
    assert imp.m[0] == pytest.approx(0.04)
    assert imp.c[0] == pytest.approx(2.8)


@pytest.mark.parametrize("lo,hi", [(40, 60), (60, 100), (100, 180), (150, 180)])
def test_designed_models_meet_the_rules_and_the_10x_guideline(lo, hi):
    band = HeartBand(hr_min_bpm=lo, hr_max_bpm=hi)
    cfg = design(band, k_s=100.0, k_m=4.0)
    a = assess(cfg)
    assert a["slave"].omega_n == pytest.approx(10 * 2 * math.pi * hi / 60)
    assert a["master"].omega_n == pytest.approx(2 * math.pi * lo / 60 / 10)
    assert a["slave"].zeta == pytest.approx(0.7) and a["master"].zeta == pytest.approx(0.7)
    assert a["slave"].ok and a["master"].ok, [r for s in a.values() for r in s.rules if not r.ok]


def test_table1_with_high_heart_rate_fails_master_filtering_and_slave_bandwidth():
    """Table 1's tuning is not meant for 100-180 bpm: omega_nm = 0.5 < 1.047 still holds, but the slave lags."""
    a = assess(PRESETS["table1"], HeartBand(hr_min_bpm=100, hr_max_bpm=180))
    assert rules(a["slave"])["slave_bandwidth"] is False  # 50 rad/s vs 18.8 rad/s: 32 deg of lag
    a_low = assess(PRESETS["table1"], HeartBand(hr_min_bpm=30, hr_max_bpm=60))
    assert rules(a_low["master"])["master_filtering"] is False  # bradycardia, Sec. 6.5.1
