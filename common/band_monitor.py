"""Heart-rate band monitor (issue 16 part 3): is the patient still in the band the running
impedances were designed for (Sec. 3.2-3.3, common.design), and what would the re-design be?

A pure step function on the estimator's output (common.heart_rate). What is compared with the
band is the mean rate: the median of the valid estimates sampled every ``sample_s`` over the last
``window_s`` (a PVC's compensatory pause or an AF run can throw single estimates far off; the
median ignores them), judged only once the window is full. The warning is raised when that median has stayed outside
[hr_min_bpm, hr_max_bpm] for ``confirm_s``; once raised it
stays at least ``hold_s`` and clears after ``clear_s`` back inside the band (so it is rate
limited: it cannot flicker with a PVC, an AF beat or one wrong estimate). Ticks without an
estimate (contact loss, free motion) neither raise nor clear it.

The advice is the band widened to take the estimate in with ``margin_bpm`` to spare, rounded
outwards to 5 beats/min, and `common.design.design` for that band with the running models'
stiffnesses and scaling: the very call `bht tune --design --hr-min --hr-max --ks --km --kp --kf`
makes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from common.config import Bilateral, HeartBand
from common.design import design

__all__ = [
    "BandMonitor",
    "BandMonitorParams",
    "BandState",
    "advised_band",
    "advised_design",
    "scheduled",
]


@dataclass(frozen=True)
class BandMonitorParams:
    band: HeartBand  # the band the running impedances were designed for
    dt: float = 1e-3  # control period [s]
    sample_s: float = 0.25  # the estimate is sampled this often [s]
    window_s: float = 6.0  # the mean rate is the median over this long [s]
    confirm_s: float = 2.0  # outside this long before the warning [s]
    hold_s: float = 10.0  # a raised warning stays at least this long [s]
    clear_s: float = 5.0  # back inside this long before it clears [s]
    margin_bpm: float = 10.0  # the advised band takes the estimate in with this to spare


class BandState(NamedTuple):
    ticks: int  # control ticks since the last sample
    samples: tuple[float, ...]  # valid estimates sampled over the window, oldest first
    mean_bpm: float  # their median (NaN: none yet)
    outside_s: float  # time the valid estimate has been outside the band [s]
    inside_s: float  # time it has been back inside [s]
    warning: bool
    warned_s: float  # time since the warning was raised [s]
    events: int  # warnings raised so far
    worst_bpm: float  # mean rate furthest out of the band while warning (NaN: none)


class BandMonitor:
    """Parameters frozen; `step` pure."""

    def __init__(self, params: BandMonitorParams) -> None:
        self.p = params

        self._every = max(1, int(round(params.sample_s / params.dt)))
        self._keep = max(1, int(round(params.window_s / params.sample_s)))

    def initial_state(self) -> BandState:
        nan = float("nan")
        return BandState(0, (), nan, 0.0, 0.0, False, 0.0, 0, nan)

    def step(self, s: BandState, bpm: float, valid: bool) -> BandState:
        """One control tick with the estimator's output (rate [beats/min], valid)."""
        ticks = s.ticks + 1
        if ticks < self._every:
            return BandState(ticks, *s[1:])  # (every tick: _replace costs 3x as much)
        p, dt = self.p, self.p.sample_s
        warned = s.warned_s + dt if s.warning else 0.0
        if not valid or not math.isfinite(bpm):  # no estimate: neither raise nor clear
            return s._replace(ticks=0, warned_s=warned)
        samples = (*s.samples[-(self._keep - 1) :], bpm) if self._keep > 1 else (bpm,)
        srt = sorted(samples)
        m = len(srt)
        mean = srt[m // 2] if m % 2 else 0.5 * (srt[m // 2 - 1] + srt[m // 2])
        full = m == self._keep  # judged only on a full window (the first estimates may be off)
        out = full and (mean < p.band.hr_min_bpm or mean > p.band.hr_max_bpm)
        outside = s.outside_s + dt if out else 0.0
        inside = 0.0 if out else s.inside_s + dt
        bpm = mean
        warning, events, worst = s.warning, s.events, s.worst_bpm
        if not warning and outside >= p.confirm_s:
            warning, events, warned, worst = True, events + 1, 0.0, bpm
        elif warning and inside >= p.clear_s and warned >= p.hold_s:
            warning, worst = False, float("nan")
        if warning and out and _distance(bpm, p.band) > _distance(worst, p.band):
            worst = bpm
        return BandState(0, samples, mean, outside, inside, warning, warned, events, worst)


def _distance(bpm: float, band: HeartBand) -> float:
    if not math.isfinite(bpm):
        return -1.0
    return max(band.hr_min_bpm - bpm, bpm - band.hr_max_bpm, 0.0)


def advised_band(band: HeartBand, bpm: float, margin_bpm: float = 10.0) -> HeartBand:
    """The band widened to hold bpm with margin_bpm to spare, rounded outwards to 5 beats/min."""
    lo = min(band.hr_min_bpm, 5.0 * math.floor((bpm - margin_bpm) / 5.0))
    hi = max(band.hr_max_bpm, 5.0 * math.ceil((bpm + margin_bpm) / 5.0))
    return HeartBand(hr_min_bpm=max(lo, 15.0), hr_max_bpm=min(hi, 300.0))


def advised_design(running: Bilateral, bpm: float, margin_bpm: float = 10.0) -> Bilateral:
    """`bht tune --design` for the advised band, with the running stiffnesses and scaling."""
    band = advised_band(running.heart_band, bpm, margin_bpm)
    k_s = float(running.slave.impedance.k[0])
    k_m = float(running.master.impedance.k[0])
    return design(band, k_s, k_m, scaling=running.scaling)


def scheduled(running: Bilateral, bpm: float, margin_bpm: float = 10.0) -> Bilateral:
    """The running config with its impedances re-designed for the advised band
    (heart_band.schedule): advised_design's models, the running gains, scaling and flags."""
    return redesigned(running, advised_band(running.heart_band, bpm, margin_bpm))


def redesigned(running: Bilateral, band: HeartBand) -> Bilateral:
    """The running config with both impedances designed for `band` (common.design.design with
    the running stiffnesses and scaling); gains and the schedule flag kept."""
    new = design(
        band,
        float(running.slave.impedance.k[0]),
        float(running.master.impedance.k[0]),
        scaling=running.scaling,
    )
    flag = {"schedule": running.heart_band.schedule}
    return running.model_copy(
        update={
            "master": running.master.model_copy(update={"impedance": new.master.impedance}),
            "slave": running.slave.model_copy(update={"impedance": new.slave.impedance}),
            "heart_band": band.model_copy(update=flag),
        }
    )
