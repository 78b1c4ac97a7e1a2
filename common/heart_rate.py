"""Online heart-rate estimation from the slave's contact force (issue 16 part 2).

The tool in contact with the beating tissue feels the heartbeat in the force along the approach
axis. The estimator finds the period of that force with the YIN difference function (de Cheveigne
and Kawahara, "YIN, a fundamental frequency estimator for speech and music", J Acoust Soc Am
111:1917, 2002), chosen over multi-harmonic trackers because its first-dip rule does not lock onto
a sub-harmonic: a periodic signal matches itself at every multiple of its period, and picking the
*first* lag where the normalised difference falls below a threshold returns the fundamental.

Pipeline, one `step` per control tick (pure: state in, new state out, no clock):

1. Decimation: the force is averaged over ``decimation`` ticks (a boxcar, also the anti-alias
   filter) to fs = 1 / (decimation dt), 100 Hz by default.
2. High-pass, first order at ``highpass_hz``: removes the mean contact force, respiration and the
   surgeon's slow force regulation, y_n = a (y_(n-1) + u_n - u_(n-1)), a = 1 / (1 + 2 pi f_c / fs).
3. Contact gate: a decimated force below ``contact_n`` is contact loss: the estimate becomes
   "no estimate" (NaN, valid False) at once and the in-contact run restarts. An estimate needs the
   whole buffer in contact.
4. Every ``update_every`` decimated samples, YIN on the buffer (frame W = ``frame_s``, lags
   tau from 60 fs / max_bpm to 60 fs / min_bpm):
   d(tau) = sum_(j<W) (y_(n-j) - y_(n-j-tau))^2 (YIN Eq. 6), d'(tau) = d(tau) tau / sum_(1..tau) d
   (Eq. 8), the first local minimum of d' below ``threshold`` (else the first one within
   ``tolerance`` of the global minimum, so that an irregular rhythm does not fall to 2T; YIN
   Sec. II.D takes the global minimum). A PVC with its full compensatory pause repeats exactly
   after two sinus intervals, so around a PVC the first dip can be at 2T (an estimate at half the
   rate): the band monitor's median (common.band_monitor) is what ignores those. A check for a
   dip at half the lag was tried and dropped: it reads a weak fundamental an octave up. The lag
   is refined by a parabola (Sec. II.E). A best d' above ``max_aperiodicity`` is "not periodic": no
   estimate (free motion, noise only).
5. The reported rate is the median of the last three YIN rates, carried to the present along the
   least-squares trend of the last ``trend_updates`` (a YIN rate describes the heart about half a
   frame plus half a period ago; a 3 bpm/s ramp would otherwise be followed ~1.4 s late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common import ordered

__all__ = ["HeartRateParams", "HeartRateEstimator", "HeartRateState"]


@dataclass(frozen=True)
class HeartRateParams:
    """Estimator settings (defaults for a 1 kHz loop and 35-220 beats/min)."""

    dt: float = 1e-3  # control period [s]
    decimation: int = 10  # ticks per decimated sample [-]
    frame_s: float = 1.0  # YIN integration window W [s]
    min_bpm: float = 35.0  # longest period searched [beats/min]
    max_bpm: float = 220.0  # shortest period searched [beats/min]
    update_every: int = 25  # decimated samples between YIN evaluations [-]
    highpass_hz: float = 0.3  # [Hz]
    contact_n: float = 0.05  # decimated force below this is contact loss [N]
    threshold: float = 0.1  # YIN absolute threshold (the paper's value) on d' [-]
    max_aperiodicity: float = 0.5  # best d' above this: no estimate [-]
    tolerance: float = 0.1  # without a dip below threshold: first minimum this near the best [-]
    trend_updates: int = 8  # YIN rates the trend is fitted to [-]
    max_slope_bpm_s: float = 6.0  # largest trend used for the extrapolation [beats/min/s]

    @property
    def fs(self) -> float:
        """Decimated sample rate [Hz]."""
        return 1.0 / (self.decimation * self.dt)

    @property
    def tau_min(self) -> int:
        return max(2, int(math.floor(60.0 * self.fs / self.max_bpm)))

    @property
    def tau_max(self) -> int:
        return int(math.ceil(60.0 * self.fs / self.min_bpm))

    @property
    def frame(self) -> int:
        return int(round(self.frame_s * self.fs))

    @property
    def buffer(self) -> int:
        """Decimated samples kept: one frame plus the longest lag plus one (parabola)."""
        return self.frame + self.tau_max + 2


class HeartRateState(NamedTuple):
    """Estimator memory; ``bpm`` is NaN and ``valid`` False while there is no estimate."""

    acc: float  # sum of the current decimation block [N]
    ticks: int  # ticks in the current block
    u_prev: float  # previous decimated force [N]
    y_prev: float  # previous high-passed sample [N]
    buf: np.ndarray  # (buffer,) high-passed samples, ring
    head: int  # next write index in buf
    in_contact: int  # consecutive in-contact decimated samples
    since_update: int  # decimated samples since the last YIN evaluation
    recent: tuple[float, ...]  # last raw YIN rates [beats/min] (median of three)
    bpm: float  # estimate [beats/min] (NaN: no estimate)
    valid: bool
    aperiodicity: float  # best d' of the last evaluation [-]


class HeartRateEstimator:
    """Parameters computed once; `step` is pure (the state is the returned value)."""

    def __init__(self, params: HeartRateParams | None = None) -> None:
        self.p = p = params or HeartRateParams()
        self._a = 1.0 / (1.0 + 2.0 * math.pi * p.highpass_hz / p.fs)
        self._n = p.buffer
        self._inv_dec = 1.0 / p.decimation

    def initial_state(self) -> HeartRateState:
        nan = float("nan")
        return HeartRateState(0.0, 0, nan, 0.0, np.zeros(self._n), 0, 0, 0, (), nan, False, nan)

    def step(self, s: HeartRateState, f: float) -> HeartRateState:
        """Advance one control tick with the contact force f [N] along the approach axis."""
        ticks = s.ticks + 1
        if ticks < self.p.decimation:
            return HeartRateState(s.acc + f, ticks, *s[2:])  # (_replace costs 3x as much)
        u = (s.acc + f) * self._inv_dec
        if not math.isfinite(u) or u < self.p.contact_n:  # contact loss: no estimate
            nan = float("nan")
            return s._replace(
                acc=0.0, ticks=0, u_prev=nan, y_prev=0.0, in_contact=0, since_update=0,
                recent=(), bpm=nan, valid=False,
            )  # fmt: skip
        y = 0.0 if math.isnan(s.u_prev) else self._a * (s.y_prev + u - s.u_prev)
        buf = s.buf.copy()
        buf[s.head] = y
        head = (s.head + 1) % self._n
        in_contact = min(s.in_contact + 1, self._n)
        since = s.since_update + 1
        s = s._replace(
            acc=0.0, ticks=0, u_prev=u, y_prev=y, buf=buf, head=head, in_contact=in_contact,
            since_update=since,
        )  # fmt: skip
        if since < self.p.update_every or in_contact < self._n:
            return s
        rate, ap = yin_rate(np.concatenate((buf[head:], buf[:head])), self.p)
        if not math.isfinite(rate):
            return s._replace(since_update=0, recent=(), bpm=float("nan"), valid=False,
                              aperiodicity=ap)  # fmt: skip
        recent = (*s.recent[-(self.p.trend_updates - 1) :], rate)
        return s._replace(
            since_update=0, recent=recent, bpm=self.rate_now(recent), valid=True,
            aperiodicity=ap,
        )  # fmt: skip

    def rate_now(self, recent: tuple[float, ...]) -> float:
        """Median of the last three YIN rates, moved to the present along the rates' trend.

        A YIN rate is the mean rate over the frame and the lag it compared, so it describes the
        heart ``D(r) = (W + 60 / r) / 2`` seconds ago. With ``trend_updates`` rates in hand, their
        least-squares slope against those times (clamped to +/- ``max_slope_bpm_s``) carries the
        median forward to now; with fewer it is the median alone (no extrapolation).
        """
        p = self.p
        last3 = recent[-3:]
        med = sorted(last3)[len(last3) // 2]
        if len(recent) < p.trend_updates:
            return med
        step = p.update_every / p.fs
        m = len(recent)
        tk = [-(m - 1 - i) * step - 0.5 * (p.frame_s + 60.0 / r) for i, r in enumerate(recent)]
        t_mean, r_mean = ordered.total(tk) / m, ordered.total(recent) / m
        sxx = ordered.total((a - t_mean) ** 2 for a in tk)
        sxy = ordered.total((a - t_mean) * (r - r_mean) for a, r in zip(tk, recent, strict=True))
        slope = sxy / sxx if sxx > 0.0 else 0.0  # least squares
        slope = max(-p.max_slope_bpm_s, min(p.max_slope_bpm_s, slope))
        i_med = m - len(last3) + sorted(range(len(last3)), key=last3.__getitem__)[len(last3) // 2]
        return med - slope * tk[i_med]


def yin_difference(x: np.ndarray, frame: int, tau_max: int) -> np.ndarray:
    """YIN Eq. (6) on the newest `frame` samples of x: d[tau] for tau = 0..tau_max, (tau_max+1,).

    Computed in the autocorrelation form of Eq. (7), r_t(0) + r_(t+tau)(0) - 2 r_t(tau), with one
    correlation and a cumulative sum (the test checks it against Eq. (6) summed directly). The
    sums are NumPy's reductions, not np.convolve or ``@``: those go to the BLAS, whose summation
    order depends on the machine (common.ordered)."""
    n = x.size
    seg = x[n - frame :]
    span = x[n - frame - tau_max :]  # (frame + tau_max,)
    lagged = np.lib.stride_tricks.sliding_window_view(span, frame)  # (tau_max + 1, frame)
    cross = np.add.reduce(lagged * seg, axis=1)[::-1]  # [tau]: sum_j seg_j x_(j - tau)
    c2 = np.concatenate(([0.0], np.cumsum(span * span)))
    energy = (c2[frame:] - c2[: tau_max + 1])[::-1]  # [tau]: energy of the window lagged tau
    return np.maximum(float(np.add.reduce(seg * seg)) + energy - 2.0 * cross, 0.0)  # YIN Eq. (7)


def yin_rate(x: np.ndarray, p: HeartRateParams) -> tuple[float, float]:
    """(rate [beats/min] or NaN, best d') of the oldest-first samples x (YIN Sec. II.B-E)."""
    d = yin_difference(x, p.frame, p.tau_max)
    cum = np.cumsum(d[1:])
    tiny = 1e-300
    dn_arr = np.concatenate(([1.0], d[1:] * np.arange(1, d.size) / np.maximum(cum, tiny)))
    dn_arr[1:][cum <= tiny] = 1.0  # Eq. (8); a flat signal is aperiodic
    lo, hi = p.tau_min, p.tau_max - 1  # keep a neighbour each side for the parabola
    below = np.flatnonzero(dn_arr[lo : hi + 1] < p.threshold)
    dn = dn_arr.tolist()
    if below.size:  # first dip below the threshold, followed down to its minimum
        tau = lo + int(below[0])
        while tau + 1 <= hi and dn[tau + 1] < dn[tau]:
            tau += 1
    else:  # none: the first local minimum within `tolerance` of the global one (not 2T, 3T)
        window = dn_arr[lo : hi + 1]
        near = np.flatnonzero(window <= float(window.min()) + p.tolerance)
        tau = lo + int(near[0])
        while tau + 1 <= hi and dn[tau + 1] < dn[tau]:
            tau += 1
    best = dn[tau]
    at_edge = (tau <= lo and dn[tau - 1] < best) or (tau >= hi and dn[tau + 1] < best)
    if best > p.max_aperiodicity or at_edge:
        return float("nan"), best  # not periodic, or the minimum lies outside the band
    y0, y1, y2 = dn[tau - 1], dn[tau], dn[tau + 1]
    den = y0 - 2.0 * y1 + y2
    shift = 0.5 * (y0 - y2) / den if den > 0.0 else 0.0
    return 60.0 * p.fs / (tau + shift), best
