"""The link model against closed forms: loss rate, mean burst length, delay moments, determinism."""

from __future__ import annotations

import math

import pytest

from common.linkmodel import LinkModel, LinkParams, pair

N = 200_000


def _runs(lost: list[bool]) -> list[int]:
    """Lengths of the runs of consecutive losses."""
    runs, n = [], 0
    for x in lost:
        if x:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    return runs + ([n] if n else [])


@pytest.mark.parametrize("loss", [0.01, 0.1, 0.3])
def test_independent_loss_rate_and_runs(loss):
    m = LinkModel(LinkParams(loss=loss), seed=1)
    lost = [m.lost() for _ in range(N)]
    rate = sum(lost) / N
    assert abs(rate - loss) < 5 * math.sqrt(loss * (1 - loss) / N)
    runs = _runs(lost)
    mean_run = sum(runs) / len(runs)  # geometric: 1 / (1 - loss)
    assert mean_run == pytest.approx(1 / (1 - loss), rel=0.05)
    # independence: P(lost | previous lost) = P(lost)
    both = sum(a and b for a, b in zip(lost, lost[1:], strict=False))
    assert both / max(1, sum(lost[:-1])) == pytest.approx(loss, abs=5 * math.sqrt(loss / sum(lost)))


@pytest.mark.parametrize(("loss", "burst"), [(0.01, 4.0), (0.05, 10.0), (0.2, 2.0)])
def test_gilbert_elliott_rate_and_burst_length(loss, burst):
    m = LinkModel(LinkParams(loss=loss, burst_len=burst), seed=2)
    lost = [m.lost() for _ in range(N * 2)]
    runs = _runs(lost)
    # bursts are geometric with mean L = 1 / r; rate = p / (p + r); both within ~5 standard errors
    mean_burst = sum(runs) / len(runs)
    sd_burst = math.sqrt(burst * (burst - 1) + 1e-12) / math.sqrt(len(runs))
    assert abs(mean_burst - burst) < 5 * sd_burst + 1e-9
    assert sum(lost) / len(lost) == pytest.approx(loss, rel=0.15)


def test_gilbert_elliott_probabilities_by_hand():
    p = LinkParams(loss=0.01, burst_len=4.0)
    assert p.p_bad_good == 0.25
    assert p.p_good_bad == pytest.approx(0.01 * 0.25 / 0.99)
    assert p.netem_args() == ["delay", "0ms", "loss", "gemodel", "0.252525%", "25%"]


@pytest.mark.parametrize(("delay", "jitter"), [(100.0, 5.0), (5.0, 5.0), (0.0, 0.0)])
def test_delay_moments_uniform(delay, jitter):
    m = LinkModel(LinkParams(delay_ms=delay, jitter_ms=jitter), seed=3)
    d = [m.delay_s() * 1e3 for _ in range(N)]
    mean = sum(d) / N
    var = sum((x - mean) ** 2 for x in d) / (N - 1)
    sd_mean = jitter / math.sqrt(3 * N)
    assert abs(mean - delay) <= 5 * sd_mean + 1e-9
    assert var == pytest.approx(jitter**2 / 3, rel=0.02, abs=1e-12)  # U(D - J, D + J)
    assert delay - jitter <= min(d) and max(d) <= delay + jitter


def test_deterministic_per_seed_and_directions_independent():
    p = LinkParams(delay_ms=50.0, jitter_ms=5.0, loss=0.05, burst_len=3.0)
    m1, m2, m3 = LinkModel(p, 7), LinkModel(p, 7), LinkModel(p, 8)
    s1 = [m1.transit() for _ in range(1000)]
    assert s1 == [m2.transit() for _ in range(1000)]
    assert s1 != [m3.transit() for _ in range(1000)]
    c2s, s2c = pair(p, 0)
    assert [c2s.transit() for _ in range(100)] != [s2c.transit() for _ in range(100)]
    assert all(d is None or 45e-3 <= d <= 55e-3 for d in s1) and None in s1


def test_no_randomness_without_impairment():
    m = LinkModel(LinkParams(delay_ms=20.0), seed=0)
    assert {m.transit() for _ in range(100)} == {0.02}
    assert not LinkParams(delay_ms=20.0).impaired
    assert LinkParams(delay_ms=100, jitter_ms=5, loss=0.01).netem_args() == [
        "delay", "100ms", "5ms", "loss", "1%"]  # fmt: skip


@pytest.mark.parametrize(
    ("kw", "word"),
    [({"delay_ms": 1.0, "jitter_ms": 2.0}, "jitter_ms"), ({"loss": 1.0}, "link.loss"),
     ({"burst_len": 0.5, "loss": 0.1}, "burst_len"), ({"loss": 0.9, "burst_len": 2.0}, "burst_len >=")],
)  # fmt: skip
def test_bad_figures_name_the_key(kw, word):
    with pytest.raises(ValueError, match=word):
        LinkParams(**kw)
