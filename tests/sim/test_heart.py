"""Heart-motion model: exact excursion, periodicity, derivatives, spectrum, HRV, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from sim.heart import HeartConfig, HeartMotion


def _extremes_refined(x: np.ndarray) -> tuple[float, float]:
    """Min and max of a densely sampled smooth periodic signal, refined by a parabola."""

    def vertex(i: int) -> float:
        y0, y1, y2 = x[i - 1], x[i], x[i + 1]
        denom = y0 - 2.0 * y1 + y2
        return float(y1 - 0.125 * (y2 - y0) ** 2 / denom) if denom != 0.0 else float(y1)

    return vertex(int(np.argmin(x))), vertex(int(np.argmax(x)))


@pytest.mark.parametrize("harmonics", [1, 3, 6, 12])
@pytest.mark.parametrize("excursion_mm", [5.0, 12.0])
def test_peak_to_peak_is_excursion(harmonics: int, excursion_mm: float) -> None:
    heart = HeartMotion(HeartConfig(harmonics=harmonics, excursion_mm=excursion_mm), 0)
    t = np.arange(400_000) * (heart.period_s / 400_000)
    x, _, _ = heart.sample(t)
    x = np.concatenate([x[-1:], x, x[:1]])  # wrap so extremes are never at the ends
    lo, hi = _extremes_refined(x)
    assert abs((hi - lo) * 1e3 - excursion_mm) < 1e-9


def test_zero_mean_over_a_beat() -> None:
    heart = HeartMotion(HeartConfig(), 0)
    t = np.arange(4096) * (heart.period_s / 4096)
    assert abs(heart.sample(t)[0].mean()) < 1e-15


@pytest.mark.parametrize("rate_bpm", [70.0, 150.0])
def test_fundamental_period(rate_bpm: float) -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=rate_bpm), 0)
    period = 60.0 / rate_bpm
    assert heart.fundamental_hz == pytest.approx(rate_bpm / 60.0, rel=1e-15)
    t = np.linspace(0.0, 3.0 * period, 3001)
    x0 = heart.sample(t)[0]
    assert np.max(np.abs(heart.sample(t + period)[0] - x0)) < 1e-15
    for m in range(2, 13):  # no shorter period
        assert np.max(np.abs(heart.sample(t + period / m)[0] - x0)) > 1e-4


def _fd_errors(heart: HeartMotion, t: np.ndarray) -> tuple[float, float, float]:
    h1, h2 = 1e-6, 1e-4
    x, v, a = heart.sample(t)
    xp, vp, _ = heart.sample(t + h1)
    xm, vm, _ = heart.sample(t - h1)
    v_fd = (xp - xm) / (2 * h1)
    a_fd = (vp - vm) / (2 * h1)
    a_fd2 = (heart.sample(t + h2)[0] - 2 * x + heart.sample(t - h2)[0]) / h2**2
    return (
        float(np.max(np.abs(v - v_fd))),
        float(np.max(np.abs(a - a_fd))),
        float(np.max(np.abs(a - a_fd2))),
    )


def test_derivatives_match_finite_differences_no_hrv() -> None:
    heart = HeartMotion(HeartConfig(respiration_mm=3.0), 0)
    t = np.random.default_rng(5).uniform(0.0, 30.0, 2000)
    ev, ea, ea2 = _fd_errors(heart, t)
    assert ev < 1e-8  # m/s, against peaks of ~0.11 m/s
    assert ea < 1e-6  # m/s^2, against peaks of ~2 m/s^2
    assert ea2 < 1e-4


def test_derivatives_match_finite_differences_with_hrv() -> None:
    heart = HeartMotion(HeartConfig(hrv_fraction=0.05, harmonics=12), 3)
    t = np.random.default_rng(6).uniform(0.0, 60.0, 4000)
    starts = heart.beat_starts(61.0)
    gap = np.min(np.abs(t[:, None] - starts[None, :]), axis=1)
    t = t[gap > 1e-3]  # a^(t) jumps at beat starts; stay clear of them
    ev, ea, ea2 = _fd_errors(heart, t)
    assert ev < 1e-8
    assert ea < 1e-6
    assert ea2 < 2e-4
    # state() (scalar path) agrees with sample() (vectorised path).
    s = np.array([heart.state(float(tt)) for tt in t[:200]])
    assert np.max(np.abs(s - np.array(heart.sample(t[:200])).T)) < 1e-12


def test_peak_velocity_and_acceleration_physiological() -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=70.0, excursion_mm=12.0, harmonics=6), 0)
    t = np.linspace(0.0, heart.period_s, 100_001)
    _, v, a = heart.sample(t)
    v_peak, a_peak = np.max(np.abs(v)) * 1e3, np.max(np.abs(a)) * 1e3
    print(f"\n70 bpm, 12 mm, 6 harmonics: peak |v| = {v_peak:.1f} mm/s, |a| = {a_peak:.0f} mm/s^2")
    assert 50.0 < v_peak < 400.0
    assert 1000.0 < a_peak < 6000.0
    fast = HeartMotion(HeartConfig(rate_bpm=150.0, harmonics=12), 0)
    _, v, a = fast.sample(np.linspace(0.0, fast.period_s, 100_001))
    print(
        f"150 bpm, 12 harmonics: |v| = {np.max(np.abs(v)) * 1e3:.0f} mm/s, "
        f"|a| = {np.max(np.abs(a)) * 1e3:.0f} mm/s^2 (porcine: > 210 mm/s, > 3800 mm/s^2)"
    )
    assert np.max(np.abs(v)) > 0.21 and np.max(np.abs(a)) > 3.8


@pytest.mark.parametrize("harmonics", [1, 4, 6, 12])
def test_spectrum_has_exactly_the_first_harmonics(harmonics: int) -> None:
    heart = HeartMotion(HeartConfig(harmonics=harmonics), 0)
    periods, per = 32, 128
    t = np.arange(periods * per) * (heart.period_s / per)
    power = np.abs(np.fft.rfft(heart.sample(t)[0])) ** 2
    total = power.sum()
    bins = periods * np.arange(1, harmonics + 1)
    assert np.all(power[bins] > 1e-6 * total)
    rest = np.delete(power, bins)
    assert rest.sum() < 1e-20 * total


def test_hrv_beat_lengths_and_continuity() -> None:
    hrv = 0.05
    heart = HeartMotion(HeartConfig(hrv_fraction=hrv), np.random.default_rng(11))
    starts = heart.beat_starts(600.0)
    lengths = np.diff(starts)
    t0 = heart.period_s
    assert np.all(np.abs(lengths / t0 - 1.0) <= hrv + 1e-12)
    assert np.std(lengths) > 0.5 * hrv * t0 / np.sqrt(3.0)  # really varies (U[-h, h]: h/sqrt3)
    assert np.std(lengths) < 1.5 * hrv * t0 / np.sqrt(3.0)
    # Continuity across every beat start; velocity is zero there (end-diastolic minimum).
    eps = 1e-9
    s = starts[1:]
    xl, vl, _ = heart.sample(s - eps)
    xr, vr, _ = heart.sample(s + eps)
    assert np.max(np.abs(xr - xl)) < 1e-12
    assert np.max(np.abs(vr - vl)) < 1e-8  # = |a| * 2 eps: no jump
    assert np.max(np.abs(heart.sample(s)[1])) < 1e-12
    # Each beat is a full cycle: the beat starts sit at the waveform's minimum.
    x_min = HeartMotion(HeartConfig(), 0).sample(np.zeros(1))[0][0]
    assert np.max(np.abs(heart.sample(s)[0] - x_min)) < 1e-12


def test_hrv_query_order_does_not_matter() -> None:
    cfg = HeartConfig(hrv_fraction=0.1)
    a, b = HeartMotion(cfg, 7), HeartMotion(cfg, 7)
    t = np.linspace(0.0, 2000.0, 5001)
    fwd = np.array([a.state(float(x)) for x in t])
    rev = np.array([b.state(float(x)) for x in t[::-1]])[::-1]
    assert np.array_equal(fwd, rev)


def test_seed_determinism() -> None:
    cfg = HeartConfig(hrv_fraction=0.05, respiration_mm=2.0)
    t = np.linspace(0.0, 50.0, 20001)
    x1 = HeartMotion(cfg, np.random.default_rng(1)).sample(t)[0]
    x1b = HeartMotion(cfg, np.random.default_rng(1)).sample(t)[0]
    x2 = HeartMotion(cfg, np.random.default_rng(2)).sample(t)[0]
    assert np.array_equal(x1, x1b)
    assert np.max(np.abs(x1 - x2)) > 1e-4
    no_hrv = HeartConfig()
    assert np.array_equal(HeartMotion(no_hrv, 1).sample(t)[0], HeartMotion(no_hrv, 2).sample(t)[0])


def test_respiration_adds_a_sinusoid() -> None:
    t = np.linspace(0.0, 20.0, 5001)
    base = HeartMotion(HeartConfig(), 0).sample(t)[0]
    resp = HeartMotion(HeartConfig(respiration_mm=4.0, respiration_hz=0.3), 0).sample(t)[0]
    np.testing.assert_allclose(resp - base, 2e-3 * np.sin(2 * np.pi * 0.3 * t), atol=1e-15)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("rate_bpm", 20.0),
        ("rate_bpm", 251.0),
        ("excursion_mm", 0.0),
        ("harmonics", 13),
        ("hrv_fraction", 0.3),
        ("respiration_hz", 0.6),
        ("respiration_mm", -1.0),
        ("seed", 3),
    ],
)
def test_bad_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValidationError, match=field):
        HeartConfig(**{field: value})


def test_config_is_frozen() -> None:
    with pytest.raises(ValidationError):
        HeartConfig().rate_bpm = 80.0  # type: ignore[misc]


# ---- rhythms like patients' (issue 16 part 1) -----------------------------------------------
# Each statistic is measured on a long generated RR series with plain NumPy, independently of
# the generator's own formulas (AR(1) coefficient, log-normal parameters, pause rule).
def _rr_ms(cfg: HeartConfig, seed: int, t_end: float = 20_000.0) -> np.ndarray:
    return 1e3 * HeartMotion(cfg, seed).beat_table(t_end)["rr"]


@pytest.mark.parametrize(("sdnn", "rmssd"), [(50.0, 42.0), (141.0, 27.0), (30.0, 55.0)])
def test_hrv_sdnn_and_rmssd_as_requested(sdnn: float, rmssd: float) -> None:
    """Short-term (Nunan 2010) and 24-h (Task Force 1996) norms, and RMSSD > SDNN (phi < 0)."""
    rr = _rr_ms(HeartConfig(sdnn_ms=sdnn, rmssd_ms=rmssd), 3)
    assert rr.size > 20_000
    assert np.std(rr) == pytest.approx(sdnn, rel=0.06)
    assert np.sqrt(np.mean(np.diff(rr) ** 2)) == pytest.approx(rmssd, rel=0.05)
    assert np.mean(rr) == pytest.approx(60e3 / 70.0, rel=0.01)


def test_hrv_is_not_white_when_rmssd_is_small() -> None:
    """RMSSD << SDNN means neighbouring beats are alike: lag-1 autocorrelation near 1 - R^2/2S^2."""
    rr = _rr_ms(HeartConfig(sdnn_ms=50.0, rmssd_ms=20.0), 4)
    d = rr - rr.mean()
    r1 = float(np.dot(d[:-1], d[1:]) / np.dot(d, d))
    assert r1 > 0.8


def test_pvc_coupling_and_compensatory_pause() -> None:
    cfg = HeartConfig(pvc_fraction=0.1, pvc_coupling=0.55)
    b = HeartMotion(cfg, 5).beat_table(5_000.0)
    t0 = 60.0 / 70.0
    pvc = np.flatnonzero(b["kind"] == 1)
    pvc = pvc[pvc + 1 < b["rr"].size]
    assert 0.07 < pvc.size / b["rr"].size < 0.11  # ~10 % of the sinus beats
    np.testing.assert_allclose(b["rr"][pvc] / t0, 0.55, rtol=1e-12)  # coupling fraction
    np.testing.assert_allclose(b["rr"][pvc] + b["rr"][pvc + 1], 2.0 * t0, rtol=1e-12)
    assert np.all(b["kind"][pvc + 1] == 2)
    # every other beat is a plain sinus beat
    rest = np.setdiff1d(np.arange(b["rr"].size), np.concatenate([pvc, pvc + 1]))
    np.testing.assert_allclose(b["rr"][rest], t0, rtol=1e-12)


def test_pvc_pause_identity_with_hrv() -> None:
    """With HRV the pause completes twice the sinus interval the PVC interrupted."""
    b = HeartMotion(HeartConfig(pvc_fraction=0.05, sdnn_ms=40.0, rmssd_ms=30.0), 6).beat_table(
        3_000.0
    )
    pvc = np.flatnonzero(b["kind"] == 1)
    pvc = pvc[pvc + 1 < b["rr"].size]
    ratio = (b["rr"][pvc] + b["rr"][pvc + 1]) / (2.0 * b["sinus_rr"][pvc])
    np.testing.assert_allclose(ratio, 1.0, rtol=1e-12)
    assert np.all(np.abs(b["rr"][pvc] / b["sinus_rr"][pvc] - 0.55) < 1e-12)


def test_af_irregularly_irregular() -> None:
    rr = _rr_ms(HeartConfig(rate_bpm=80.0, af_cv=0.2), 7)
    cv = np.std(rr) / np.mean(rr)
    assert 0.18 < cv < 0.22  # high variability
    assert np.mean(rr) == pytest.approx(60e3 / 80.0, rel=0.01)
    d = rr - rr.mean()
    for lag in (1, 2, 3, 5):  # no memory: |r| within ~4 standard errors of zero
        r = float(np.dot(d[:-lag], d[lag:]) / np.dot(d, d))
        assert abs(r) < 4.0 / np.sqrt(rr.size)
    # no compensatory pattern: short beats are not followed by long ones more than by chance
    short = rr[:-1] < np.percentile(rr, 20)
    assert abs(np.mean(rr[1:][short]) - np.mean(rr)) < 0.03 * np.mean(rr)
    skew = float(np.mean(d**3) / np.std(rr) ** 3)
    assert skew > 0.3  # log-normal: right-skewed (~3 cv + cv^3 = 0.61)


def test_ramp_rate_follows_the_schedule() -> None:
    sched = ((0.0, 60.0), (10.0, 60.0), (40.0, 150.0))
    heart = HeartMotion(HeartConfig(rate_bpm=60.0, rate_schedule=sched), 0)
    t = np.arange(0.0, 60.0, 0.01)
    est = np.array([heart.rate_bpm_at(float(x)) for x in t])
    want = np.interp(t, [k[0] for k in sched], [k[1] for k in sched])
    # the rate of the beat in progress was set at its start, at most one beat (< 1 s) earlier
    assert np.max(np.abs(est - want)) <= 3.0 * 1.0 + 1e-9  # 3 bpm/s slope
    assert np.all(est[t < 10.0] == 60.0) and np.all(est[t > 41.0] == pytest.approx(150.0))
    b = heart.beat_table(60.0)
    knots_t, knots_bpm = [k[0] for k in sched], [k[1] for k in sched]
    np.testing.assert_allclose(
        60.0 / b["rr"], np.interp(b["start"], knots_t, knots_bpm), rtol=1e-12
    )


def test_step_change_of_rate() -> None:
    sched = ((20.0, 70.0), (20.001, 150.0))
    heart = HeartMotion(HeartConfig(rate_schedule=sched), 0)
    b = heart.beat_table(40.0)
    assert np.all(60.0 / b["rr"][b["start"] < 20.0] == pytest.approx(70.0))
    assert np.all(60.0 / b["rr"][b["start"] > 20.001] == pytest.approx(150.0))


RHYTHMS = {
    "hrv": HeartConfig(sdnn_ms=50.0, rmssd_ms=42.0, respiration_mm=3.0),
    "pvc": HeartConfig(pvc_fraction=0.1),
    "af": HeartConfig(rate_bpm=80.0, af_cv=0.2),
    "ramp": HeartConfig(rate_bpm=60.0, rate_schedule=((0.0, 60.0), (5.0, 60.0), (35.0, 150.0))),
}


@pytest.mark.parametrize("name", list(RHYTHMS))
def test_waveform_continuous_across_irregular_beats(name: str) -> None:
    """No jump in position or velocity at any beat boundary; sampled finely, no step either."""
    heart = HeartMotion(RHYTHMS[name], 8)
    starts = heart.beat_starts(60.0)[1:]
    eps = 1e-9
    xl, vl, _ = heart.sample(starts - eps)
    xr, vr, _ = heart.sample(starts + eps)
    assert np.max(np.abs(xr - xl)) < 1e-11
    assert np.max(np.abs(vr - vl)) < 1e-7
    t = np.arange(0.0, 60.0, 1e-4)
    x, v, _ = heart.sample(t)
    # a jump would show as a sample difference far above |v| dt (peak |v| ~ 0.3 m/s)
    assert np.max(np.abs(np.diff(x))) < 1.05 * np.max(np.abs(v)) * 1e-4
    s = np.array([heart.state(float(tt)) for tt in t[::997]])
    assert np.max(np.abs(s - np.array(heart.sample(t[::997])).T)) < 1e-12


@pytest.mark.parametrize("name", list(RHYTHMS))
def test_rhythm_is_seeded_and_query_order_free(name: str) -> None:
    cfg = RHYTHMS[name]
    t = np.linspace(0.0, 600.0, 3001)
    a, b = HeartMotion(cfg, 9), HeartMotion(cfg, 9)
    fwd = np.array([a.state(float(x)) for x in t])
    rev = np.array([b.state(float(x)) for x in t[::-1]])[::-1]
    assert np.array_equal(fwd, rev)


def test_regular_heart_rate_is_constant() -> None:
    heart = HeartMotion(HeartConfig(rate_bpm=110.0), 0)
    assert {heart.rate_bpm_at(float(t)) for t in np.linspace(0, 30, 301)} == {110.0}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rmssd_ms": 10.0}, "rmssd_ms"),
        ({"sdnn_ms": 10.0, "rmssd_ms": 30.0}, "rmssd_ms"),
        ({"af_cv": 0.2, "pvc_fraction": 0.1}, "af_cv"),
        ({"rate_schedule": ((0.0, 60.0), (0.0, 70.0))}, "rate_schedule"),
        ({"rate_schedule": ((0.0, 300.0),)}, "rate_schedule"),
        ({"pvc_coupling": 0.9}, "pvc_coupling"),
    ],
)
def test_bad_rhythm_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValidationError, match=match):
        HeartConfig(**kwargs)
