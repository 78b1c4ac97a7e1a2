"""Heart-rate estimator (common.heart_rate) on the simulated heart's force, offline.

The force is what a compliant contact feels, f = f0 + k x_heart(t) + noise, with x_heart from
sim.heart (the same waveform the closed loop uses) and the truth from the simulator's own rate
(HeartMotion.rate_bpm_at), not from the estimator.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.heart_rate import HeartRateEstimator, HeartRateParams, yin_difference
from sim.heart import HeartConfig, HeartMotion

DT = 1e-3
RAMP = ((0.0, 60.0), (15.0, 60.0), (45.0, 150.0))


def _force(heart: HeartMotion, t: np.ndarray, seed: int = 0) -> np.ndarray:
    noise = 0.005 * np.random.default_rng(seed).standard_normal(t.size)  # the sensor's (N)
    return 0.9 + 100.0 * heart.sample(t)[0] + noise


def _estimate(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    est = HeartRateEstimator(HeartRateParams(dt=DT))
    s = est.initial_state()
    bpm, valid = np.full(f.size, np.nan), np.zeros(f.size, bool)
    for i, fi in enumerate(f.tolist()):
        s = est.step(s, fi)
        bpm[i], valid[i] = s.bpm, s.valid
    return bpm, valid


@pytest.mark.parametrize("rate", [40.0, 70.0, 110.0, 150.0])
@pytest.mark.parametrize("harmonics", [6, 12])
def test_fixed_rates_within_3_bpm_after_10_s(rate: float, harmonics: int) -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=rate, harmonics=harmonics), 0)
    t = np.arange(0.0, 25.0, DT)
    bpm, valid = _estimate(_force(heart, t))
    late = t >= 10.0
    assert valid[late].all()
    assert np.max(np.abs(bpm[late] - rate)) <= 3.0  # so no lock at rate / 2 or 2 rate either
    assert np.flatnonzero(valid)[0] * DT < 5.0  # an estimate within 5 s of contact


@pytest.mark.parametrize("ratio", [0.3, 3.0])
def test_no_lock_onto_a_sub_or_super_harmonic(ratio: float) -> None:
    """A weak fundamental under a strong 2nd harmonic (ratio 0.3) and the reverse: the period
    is that of the fundamental either way (a multi-harmonic tracker's classic failure)."""
    w = 2 * np.pi * 80.0 / 60.0
    t = np.arange(0.0, 15.0, DT)
    f = 1.0 + 0.2 * (ratio * np.sin(w * t) + np.sin(2 * w * t + 0.7))
    bpm, valid = _estimate(f)
    assert valid[t >= 5.0].all()
    assert np.max(np.abs(bpm[t >= 5.0] - 80.0)) < 1.0


def test_ramp_followed_within_3_bpm() -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=60.0, rate_schedule=RAMP), 1)
    t = np.arange(0.0, 55.0, DT)
    bpm, valid = _estimate(_force(heart, t, 1))
    truth = np.array([heart.rate_bpm_at(x) for x in t.tolist()])
    late = t >= 10.0
    assert valid[late].all()
    err = bpm[late] - truth[late]
    print(
        f"\nramp: RMS {np.sqrt(np.mean(err**2)):.2f} bpm, p95 {np.percentile(np.abs(err), 95):.2f}"
    )
    assert np.sqrt(np.mean(err**2)) <= 1.5
    assert np.percentile(np.abs(err), 95) <= 3.0


def test_free_motion_gives_no_estimate() -> None:
    """Sensor noise only (no contact), and contact with an aperiodic force: no estimate."""
    rng = np.random.default_rng(2)
    _, valid = _estimate(0.005 * rng.standard_normal(20_000))
    assert not valid.any()
    bpm, valid = _estimate(0.9 + 0.3 * rng.standard_normal(20_000))
    assert not valid.any() and np.isnan(bpm).all()


def test_contact_loss_drops_the_estimate_at_once_and_it_comes_back() -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=90.0), 0)
    t = np.arange(0.0, 30.0, DT)
    f = _force(heart, t)
    lost = (t >= 12.0) & (t < 14.0)
    f[lost] = 0.002  # tool off the tissue
    bpm, valid = _estimate(f)
    assert valid[(t > 8.0) & (t < 12.0)].all()
    assert not valid[(t >= 12.01) & (t < 14.0)].any()  # within one decimation block (10 ms)
    assert np.isnan(bpm[(t >= 12.01) & (t < 14.0)]).all()
    back = t >= 14.0 + 3.5  # a full buffer of contact again
    assert valid[back].all() and np.max(np.abs(bpm[back] - 90.0)) < 1.0


def test_step_is_pure() -> None:
    est = HeartRateEstimator()
    heart = HeartMotion(HeartConfig(), 0)
    f = _force(heart, np.arange(0.0, 4.0, DT))
    s = est.initial_state()
    for fi in f.tolist():
        s = est.step(s, fi)
    buf = s.buf.copy()
    a, b = est.step(s, 1.0), est.step(s, 1.0)
    assert np.array_equal(s.buf, buf)  # the given state is not changed
    assert all(
        np.array_equal(x, y, equal_nan=True) if isinstance(x, np.ndarray) else x == y or x != x
        for x, y in zip(a, b, strict=True)
    )


def test_yin_difference_against_its_definition() -> None:
    """The fast form (Eq. 7) against Eq. (6) summed directly: d(tau) = sum (x_j - x_(j-tau))^2."""
    x = np.random.default_rng(3).standard_normal(300)
    frame, tau_max = 100, 150
    d = yin_difference(x, frame, tau_max)
    n = x.size
    seg = x[n - frame :]
    want = [float(np.sum((seg - x[n - frame - tau : n - tau]) ** 2)) for tau in range(tau_max + 1)]
    np.testing.assert_allclose(d, want, rtol=1e-10, atol=1e-10)
