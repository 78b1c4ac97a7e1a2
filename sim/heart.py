"""Beating-heart motion: displacement of the mitral annulus along world x.

The paper's experiments move the tissue with a heart simulator along one axis at 70 bpm
(Sec. 6.1-6.3) and ~150 bpm (Sec. 6.4), and quote annulus velocities above 210 mm/s and
accelerations above 3800 mm/s^2 (Sec. 1, ref. [7], porcine). This module stands in for that
simulator: a periodic waveform of a few harmonics of the heart rate, optional beat-to-beat
variability of the period and an optional slow respiratory drift.

Waveform (a modelling choice, not a measurement)
------------------------------------------------
One beat is built, in beat phase ``u`` in [0, 1), as the integral of three velocity pulses,
each a von Mises bump ``A_j * 2*pi*p_vM(2*pi*(u - mu_j); kappa_j)``:

========================  =====  ======  =======  ==========================================
pulse                     A_j    mu_j    kappa_j  meaning
========================  =====  ======  =======  ==========================================
systolic (s')             +1.0   0.16    12       annulus descends towards the apex
early diastolic (e')      -0.7   0.46    40       fast return after valve opening
atrial kick (a')          -0.3   0.88    40       late return with atrial contraction
========================  =====  ======  =======  ==========================================

The areas sum to zero, so the displacement is periodic. Its Fourier series is exact: the
von Mises bump has harmonic ratios ``rho_k = I_k(kappa)/I_0(kappa)`` (modified Bessel), so the
displacement's k-th harmonic is ``sum_j A_j rho_jk/(pi k) sin(2 pi k (u - mu_j))``. The series
is cut at ``harmonics`` terms, shifted so that phase 0 is the end-diastolic minimum (where the
velocity is exactly zero, so a change of beat period there leaves the velocity continuous),
and scaled so that its peak-to-peak is exactly ``excursion_mm``. Positive x is the systolic
direction. The displacement has zero mean (no constant term).

Resulting peaks at 70 bpm and 12 mm peak-to-peak (see tests/sim/test_heart.py):
6 harmonics: about 113 mm/s and 1960 mm/s^2; 12 harmonics: about 148 mm/s and 4000 mm/s^2;
at 150 bpm (Sec. 6.4) with 6 harmonics: about 243 mm/s and 9000 mm/s^2.
Human tissue-Doppler annulus velocities are ~80-150 mm/s; the porcine 210 mm/s / 3800 mm/s^2
of ref. [7] are reached at higher rates (velocity scales with the rate, acceleration with its
square). The truncated series wiggles slightly in diastasis (several direction changes per
beat), which is in the spirit of the "three direction changes in ~100 ms" of the literature.

Beat-to-beat variability, uniform (``hrv_fraction``)
---------------------------------------------------
Beat k lasts ``T_k = T0 (1 + hrv_fraction * u_k)`` with ``u_k ~ U[-1, 1]`` i.i.d., drawn from a
generator seeded once from the ``rng`` given to the constructor. The phase is continuous and
advances at the constant rate ``1/T_k`` within beat k, so within a beat position, velocity and
acceleration are exact analytic derivatives. Beats start at the zero-velocity minimum, so
position and velocity are continuous across beats; acceleration jumps there by a fraction of
about ``2 * hrv_fraction`` of its (small) value. Before t = 0 the nominal period is used.

Rhythms like patients' (issue 16; docs/heart.md)
-------------------------------------------------
Any of the fields below turns on the general beat sequence (the uniform ``hrv_fraction`` alone
keeps the path above, draw for draw). Beat k starts at ``s_k`` and lasts ``RR_k``; within it the
phase advances at ``1/RR_k`` as above, so every beat is one full template cycle from minimum to
minimum and position and velocity stay continuous across irregular beats.

- Rate schedule (``rate_schedule``): knots ``(t_s, bpm)``, piecewise linear in time, held at the
  end values outside them (a step is two knots close together). The sinus interval of a beat is
  ``60 / rate(s_k)``, the rate at its start; with no knots it is ``60 / rate_bpm``.
- Heart-rate variability (``sdnn_ms``, ``rmssd_ms``): ``RR_k = RR_sinus + SDNN * e_k`` with
  ``e_k`` a unit-variance Gaussian AR(1) process, ``e_k = phi e_(k-1) + sqrt(1 - phi^2) w_k``.
  Its standard deviation is SDNN and ``E[(RR_(k+1) - RR_k)^2] = 2 SDNN^2 (1 - phi)``, so
  ``phi = 1 - RMSSD^2 / (2 SDNN^2)`` gives the requested RMSSD (hence ``RMSSD <= 2 SDNN``).
  Published resting values: 24-h norms SDNN 141 +/- 39 ms, RMSSD 27 +/- 12 ms (Task Force of the
  ESC and NASPE, Eur Heart J 17:354, 1996); short-term (5 min) resting norms SDNN 50 +/- 16 ms,
  RMSSD 42 +/- 15 ms (Nunan, Sandercock, Brodie, Pacing Clin Electrophysiol 33:1407, 2010; from
  memory, unverified). The `hrv` scenario uses the short-term values (a procedure is minutes).
- Premature ventricular contractions (``pvc_fraction``, ``pvc_coupling``): each sinus beat is,
  with probability ``pvc_fraction``, replaced by a PVC of ``RR = pvc_coupling * RR_sinus``
  (coupling about 50-60 % of the cycle), followed by a full compensatory pause of
  ``(2 - pvc_coupling) * RR_sinus``, so that the PVC's RR plus the next RR is twice the sinus RR
  (the sinus node is not reset). The PVC beat has the normal template, compressed in time (a
  modelling choice: its reduced stroke is not modelled).
- Atrial fibrillation (``af_cv``): RR intervals drawn independently (no autocorrelation, no
  compensatory pause: "irregularly irregular") from a log-normal distribution with mean
  ``RR_sinus`` and coefficient of variation ``af_cv``. A log-normal is positive and right-skewed,
  as AF RR histograms are; AF RR coefficients of variation of about 0.15-0.3 against under about
  0.05 in sinus rhythm at rest are what RR-irregularity AF detectors separate (e.g. Tateno and
  Glass, Physiol Meas 22:1, 2001; from memory, unverified). The missing atrial kick is not
  modelled (the template keeps its a' pulse).

Every RR is clipped below at 0.3 RR_sinus. ``rate_bpm_at(t)`` is the instantaneous heart rate
``60 / RR_k`` of the beat in progress (what a beat-to-beat monitor shows).

Respiration
-----------
``x_resp(t) = (respiration_mm / 2) * sin(2 pi respiration_hz t)``, added to the cardiac motion.
``excursion_mm`` is the peak-to-peak of the cardiac part alone.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy.special import ive

from common import jit

__all__ = ["HeartConfig", "HeartMotion", "mitral_annulus_coefficients", "MITRAL_PULSES"]

TWO_PI = 2.0 * math.pi

# (area A_j, centre mu_j [beat fraction], concentration kappa_j) of the velocity pulses.
MITRAL_PULSES: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.16, 12.0),  # systolic s'
    (-0.7, 0.46, 40.0),  # early diastolic e'
    (-0.3, 0.88, 40.0),  # atrial kick a'
)

SINUS, PVC, PAUSE = 0, 1, 2  # beat kinds (beat_table)
RR_FLOOR = 0.3  # lowest RR as a fraction of the sinus RR
_BEAT_CHUNK = 512  # beats drawn at a time (fixed, so draws do not depend on the query pattern)


class HeartConfig(BaseModel):
    """Heart-motion parameters (the seed is not here: pass an rng to HeartMotion)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rate_bpm: float = Field(70.0, gt=20.0, le=250.0, description="Heart rate [beats/min].")
    excursion_mm: float = Field(
        12.0, gt=0.0, le=40.0, description="Peak-to-peak cardiac displacement [mm]."
    )
    harmonics: int = Field(6, ge=1, le=12, description="Number of harmonics of the heart rate.")
    hrv_fraction: float = Field(
        0.0, ge=0.0, le=0.2, description="Max fractional beat-period deviation (U[-h, h]) [-]."
    )
    respiration_mm: float = Field(
        0.0, ge=0.0, le=40.0, description="Peak-to-peak respiratory drift along x [mm]."
    )
    respiration_hz: float = Field(0.25, ge=0.1, le=0.5, description="Respiratory frequency [Hz].")
    sdnn_ms: float = Field(
        0.0, ge=0.0, le=300.0, description="HRV: standard deviation of the RR intervals [ms]."
    )
    rmssd_ms: float = Field(
        0.0, ge=0.0, le=300.0, description="HRV: RMS of successive RR differences [ms]."
    )
    pvc_fraction: float = Field(
        0.0, ge=0.0, le=0.5, description="Share of sinus beats replaced by a PVC [-]."
    )
    pvc_coupling: float = Field(
        0.55, ge=0.3, le=0.8, description="PVC coupling interval / sinus RR [-]."
    )
    af_cv: float = Field(
        0.0, ge=0.0, le=0.5, description="Atrial fibrillation: RR coefficient of variation [-]."
    )
    rate_schedule: tuple[tuple[float, float], ...] = Field(
        (), description="Rate knots (t [s], rate [beats/min]), piecewise linear; () = rate_bpm."
    )

    @model_validator(mode="after")
    def _consistent(self) -> HeartConfig:
        if self.rmssd_ms > 0.0 and self.sdnn_ms == 0.0:
            raise ValueError("rmssd_ms needs sdnn_ms > 0")
        if self.rmssd_ms > 2.0 * self.sdnn_ms:
            raise ValueError(f"rmssd_ms ({self.rmssd_ms}) must not exceed 2 * sdnn_ms")
        if self.af_cv > 0.0 and (self.pvc_fraction > 0.0 or self.sdnn_ms > 0.0):
            raise ValueError("af_cv excludes pvc_fraction and sdnn_ms (AF has no sinus rhythm)")
        times = [k[0] for k in self.rate_schedule]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError("rate_schedule times must increase strictly")
        if any(not 20.0 < k[1] <= 250.0 for k in self.rate_schedule):
            raise ValueError("rate_schedule rates must be in (20, 250] beats/min")
        return self

    @property
    def irregular(self) -> bool:
        """True when the general beat sequence is needed (any rhythm field set)."""
        return bool(self.sdnn_ms or self.pvc_fraction or self.af_cv or self.rate_schedule)

    def sinus_rate_bpm(self, t: float) -> float:
        """The scheduled (sinus) rate [beats/min] at time t [s]."""
        ks = self.rate_schedule
        if not ks:
            return self.rate_bpm
        return float(np.interp(t, [k[0] for k in ks], [k[1] for k in ks]))


def mitral_annulus_coefficients(harmonics: int) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised Fourier coefficients (cos, sin) of the template beat, phase origin at mu=0.

    Returns ``(a, b)``, each ``(harmonics,)``, with f(u) = sum_k a_k cos(2 pi k u) +
    b_k sin(2 pi k u), k = 1..harmonics, the integral of the MITRAL_PULSES velocity bumps.
    """
    k = np.arange(1, harmonics + 1, dtype=float)
    a = np.zeros(harmonics)
    b = np.zeros(harmonics)
    for area, mu, kappa in MITRAL_PULSES:
        rho = ive(k, kappa) / ive(0, kappa)  # exponentially scaled: ratio is exact and stable
        c = area * rho / (math.pi * k)
        phase = (TWO_PI * mu * k).tolist()
        b += c * _cos(phase)
        a -= c * _sin(phase)
    return a, b


# The beat's coefficients and phase origin are computed with the C library's cos and sin, one
# value at a time: NumPy's np.cos / np.sin pick a SIMD implementation by the CPU (on AVX-512, one
# that differs in the last bits), and every heart state inherits these numbers (common.ordered).
def _cos(x: list[float]) -> np.ndarray:
    return np.array([math.cos(v) for v in x])


def _sin(x: list[float]) -> np.ndarray:
    return np.array([math.sin(v) for v in x])


def _eval(a: np.ndarray, b: np.ndarray, u: np.ndarray, order: int) -> np.ndarray:
    """d^order f / du^order of the series (a, b) at beat phases u (vectorised)."""
    k = np.arange(1, a.size + 1, dtype=float)
    w = TWO_PI * np.multiply.outer(u, k)
    c, s = np.cos(w), np.sin(w)
    g = (TWO_PI * k) ** order
    # Derivatives rotate (cos, sin) by 90 degrees each order.
    rot = [(a, b), (b, -a), (-a, -b), (-b, a)][order % 4]
    return np.add.reduce(c * (rot[0] * g), axis=1) + np.add.reduce(s * (rot[1] * g), axis=1)


def _eval_at(a: np.ndarray, b: np.ndarray, u: float, order: int) -> float:
    """``_eval`` at one phase u, with the C library's cos and sin (see _cos) and the sum over
    the harmonics left to right: the values that fix the beat's phase origin and scale."""
    g0, rot = TWO_PI, [(a, b), (b, -a), (-a, -b), (-b, a)][order % 4]
    total = 0.0
    for k, (ra, rb) in enumerate(zip(rot[0].tolist(), rot[1].tolist(), strict=True), start=1):
        w, g = g0 * u * k, (g0 * k) ** order
        total += math.cos(w) * (ra * g) + math.sin(w) * (rb * g)
    return total


def _refine_extremum(a: np.ndarray, b: np.ndarray, u0: float) -> float:
    """Newton on f'(u) = 0 from a grid point; returns the refined phase."""
    u = u0
    for _ in range(20):
        d1 = _eval_at(a, b, u, 1)
        d2 = _eval_at(a, b, u, 2)
        step = d1 / d2
        u -= step
        if abs(step) < 1e-15:
            break
    return u


def _shift(a: np.ndarray, b: np.ndarray, u_star: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of g(u) = f(u + u_star)."""
    kp = (TWO_PI * u_star * np.arange(1, a.size + 1)).tolist()
    c, s = _cos(kp), _sin(kp)
    return a * c + b * s, b * c - a * s


class HeartMotion:
    """Mitral-annulus displacement x(t) [m] along world x, with exact derivatives.

    ``state(t)`` is the fast single call (pure Python floats, a few µs); ``sample(t)`` is the
    vectorised version for plots and tests. Queries may come in any order; the beat sequence
    is fixed at construction by one integer drawn from ``rng``.
    """

    def __init__(self, config: HeartConfig, rng: np.random.Generator | int) -> None:
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        self.config = config
        self._period0 = 60.0 / config.rate_bpm
        self._a, self._b = self._normalised_coefficients(config)  # (N,), [m]
        n = config.harmonics
        ks = range(1, n + 1)
        # Python-float tables for the per-call recurrence.
        self._ca = [float(x) for x in self._a]
        self._cb = [float(x) for x in self._b]
        self._ka = [k * float(x) for k, x in zip(ks, self._a, strict=True)]
        self._kb = [k * float(x) for k, x in zip(ks, self._b, strict=True)]
        self._kka = [k * k * float(x) for k, x in zip(ks, self._a, strict=True)]
        self._kkb = [k * k * float(x) for k, x in zip(ks, self._b, strict=True)]
        self._table = np.array([self._ca, self._cb, self._ka, self._kb, self._kka, self._kkb])
        self._compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        if self._compiled:  # load (or compile) the kernel now, not on the first call
            _harmonics_kernel(self._table, 0.0)
        self._resp_amp = 0.5e-3 * config.respiration_mm
        self._resp_w = TWO_PI * config.respiration_hz
        if self._compiled:
            _stages_kernel(self._table, 1.0, 0.0, 0.0, 0.0, 0.0, np.empty(0), np.empty(0))
        # Beat sequence (only used when hrv_fraction > 0).
        self._beat_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        self._starts: list[float] = [0.0]  # beat k starts at _starts[k]
        self._periods: list[float] = []
        self._kinds: list[int] = []  # SINUS, PVC or PAUSE (general sequence only)
        self._sinus: list[float] = []  # the sinus RR each beat stands in for [s]
        self._ar = float("nan")  # HRV AR(1) state e_(k-1) (nan before the first beat)
        self._pvc_sinus = 0.0  # sinus RR of the PVC whose compensatory pause is due (0: none)
        self._irregular = config.hrv_fraction > 0.0 or config.irregular
        self._last = 0  # cached beat index for sequential queries

    @staticmethod
    def _normalised_coefficients(config: HeartConfig) -> tuple[np.ndarray, np.ndarray]:
        a, b = mitral_annulus_coefficients(config.harmonics)
        grid = np.arange(4096) / 4096.0
        x = _eval(a, b, grid, 0)
        u_min = _refine_extremum(a, b, float(grid[np.argmin(x)]))
        u_max = _refine_extremum(a, b, float(grid[np.argmax(x)]))
        x_min = _eval_at(a, b, u_min, 0)
        x_max = _eval_at(a, b, u_max, 0)
        scale = 1e-3 * config.excursion_mm / (x_max - x_min)
        a, b = _shift(a, b, u_min)
        return a * scale, b * scale

    @property
    def fundamental_hz(self) -> float:
        """Nominal heart rate [Hz] (rate_bpm / 60)."""
        return 1.0 / self._period0

    @property
    def period_s(self) -> float:
        """Nominal beat period T0 [s]."""
        return self._period0

    @property
    def coefficients_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised (cos, sin) coefficients [m] of harmonics 1..N in beat phase."""
        return self._a.copy(), self._b.copy()

    # -- beat sequence -------------------------------------------------------------------
    def _extend(self, t: float) -> None:
        if self.config.irregular:
            self._extend_rhythm(t)
            return
        h = self.config.hrv_fraction
        while self._starts[-1] <= t:
            u = self._beat_rng.uniform(-1.0, 1.0, _BEAT_CHUNK)
            for p in (self._period0 * (1.0 + h * u)).tolist():
                self._periods.append(p)
                self._starts.append(self._starts[-1] + p)

    def _extend_rhythm(self, t: float) -> None:
        """The general beat sequence (schedule, HRV, PVC, AF; module docstring), chunk by chunk.

        Each chunk draws the same four arrays whatever is switched on, so the sequence depends
        only on the seed and the config, never on the query pattern.
        """
        c = self.config
        h = c.hrv_fraction
        sd = 1e-3 * c.sdnn_ms
        phi = 1.0 - (c.rmssd_ms / c.sdnn_ms) ** 2 / 2.0 if c.sdnn_ms > 0.0 else 0.0
        innov = math.sqrt(max(0.0, 1.0 - phi * phi))
        s_ln = math.sqrt(math.log1p(c.af_cv**2))
        while self._starts[-1] <= t:
            rng = self._beat_rng
            u = rng.uniform(-1.0, 1.0, _BEAT_CHUNK).tolist()
            z = rng.standard_normal(_BEAT_CHUNK).tolist()
            p = rng.random(_BEAT_CHUNK).tolist()
            g = rng.standard_normal(_BEAT_CHUNK).tolist()
            for i in range(_BEAT_CHUNK):
                base = 60.0 / c.sinus_rate_bpm(self._starts[-1])
                e = z[i] if math.isnan(self._ar) else phi * self._ar + innov * z[i]
                self._ar = e
                sinus = base * (1.0 + h * u[i]) + sd * e
                if c.af_cv > 0.0:
                    rr, kind = base * math.exp(s_ln * g[i] - 0.5 * s_ln * s_ln), SINUS
                elif self._pvc_sinus > 0.0:
                    sinus = self._pvc_sinus
                    rr, kind = (2.0 - c.pvc_coupling) * sinus, PAUSE
                    self._pvc_sinus = 0.0
                elif p[i] < c.pvc_fraction:
                    rr, kind = c.pvc_coupling * sinus, PVC
                    self._pvc_sinus = sinus
                else:
                    rr, kind = sinus, SINUS
                rr = max(rr, RR_FLOOR * base)
                self._periods.append(rr)
                self._kinds.append(kind)
                self._sinus.append(sinus)
                self._starts.append(self._starts[-1] + rr)

    def beat_table(self, t_end: float) -> dict[str, np.ndarray]:
        """Beats that start in [0, t_end]: ``start`` [s], ``rr`` [s], ``kind`` (SINUS, PVC,
        PAUSE) and ``sinus_rr`` (the sinus interval each beat stands in for) [s]."""
        starts = self.beat_starts(t_end)
        n = starts.size
        if not self._irregular:
            rr = np.full(n, self._period0)
            return {"start": starts, "rr": rr, "kind": np.zeros(n, int), "sinus_rr": rr}
        kinds = np.asarray(self._kinds[:n]) if self._kinds else np.zeros(n, int)
        sinus = np.asarray(self._sinus[:n]) if self._sinus else np.asarray(self._periods[:n])
        return {
            "start": starts,
            "rr": np.asarray(self._periods[:n]),
            "kind": kinds,
            "sinus_rr": sinus,
        }

    def rate_bpm_at(self, t: float) -> float:
        """Instantaneous heart rate [beats/min] at time t: 60 / RR of the beat in progress."""
        if not self._irregular or t < 0.0:
            return self.config.rate_bpm
        return 60.0 * self._phase(t)[1]

    def beat_starts(self, t_end: float) -> np.ndarray:
        """Start times [s] of all beats that start in [0, t_end]."""
        if not self._irregular:
            return np.arange(0.0, t_end + 1e-12, self._period0)
        self._extend(t_end)
        s = np.asarray(self._starts)
        return s[s <= t_end]

    def _phase(self, t: float) -> tuple[float, float]:
        """Beat phase fraction in [0, 1) and phase rate [1/s] at time t."""
        if not self._irregular or t < 0.0:
            th = t / self._period0
            return th - math.floor(th), 1.0 / self._period0
        k = self._last
        starts = self._starts
        if not (k + 1 < len(starts) and starts[k] <= t < starts[k + 1]):
            if t >= starts[-1]:
                self._extend(t)
            k = bisect.bisect_right(starts, t) - 1
            self._last = k
        rate = 1.0 / self._periods[k]
        return min((t - starts[k]) * rate, math.nextafter(1.0, 0.0)), rate

    # -- evaluation ----------------------------------------------------------------------
    def state(self, t: float) -> tuple[float, float, float]:
        """(x [m], v [m/s], a [m/s^2]) at time t [s]; exact derivatives within a beat."""
        u, rate = self._phase(t)
        w = TWO_PI * u
        if self._compiled:  # the loop below, compiled
            x, v, a = _harmonics_kernel(self._table, w)
            return self._finish(t, rate, x, v, a)
        c1, s1 = math.cos(w), math.sin(w)
        ck, sk = c1, s1
        x = v = a = 0.0
        for ca, cb, ka, kb, kka, kkb in zip(
            self._ca, self._cb, self._ka, self._kb, self._kka, self._kkb, strict=True
        ):
            x += ca * ck + cb * sk
            v += kb * ck - ka * sk
            a -= kka * ck + kkb * sk
            ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        return self._finish(t, rate, x, v, a)

    def stage_states(self, t: float, h: float, x: np.ndarray, v: np.ndarray) -> None:
        """x[i], v[i] = state(t_i)[:2] at t_i = t + h + ... + h (i + 1 terms, summed one at a
        time as a substep loop advances its clock), for i < len(x): a plant's heart stage over
        one control period, in one call on the compiled path (a regular rhythm's phase is a
        closed form of t; an irregular one's beat search stays in Python, through ``state``)."""
        if self._compiled and not self._irregular:  # the loop below, compiled
            _stages_kernel(self._table, self._period0, self._resp_amp, self._resp_w, t, h, x, v)
            return
        for i in range(x.shape[0]):
            t += h
            x[i], v[i], _ = self.state(t)

    def _finish(
        self, t: float, rate: float, x: float, v: float, a: float
    ) -> tuple[float, float, float]:
        """state(t) from the harmonic sums at the beat phase: the phase rate's chain rule, then
        respiration."""
        g = TWO_PI * rate
        v *= g
        a *= g * g
        if self._resp_amp:
            wr = self._resp_w
            sr, cr = math.sin(wr * t), math.cos(wr * t)
            x += self._resp_amp * sr
            v += self._resp_amp * wr * cr
            a -= self._resp_amp * wr * wr * sr
        return x, v, a

    def position(self, t: float) -> float:
        """Displacement x(t) [m] about the mean position."""
        return self.state(t)[0]

    def velocity(self, t: float) -> float:
        """Velocity dx/dt [m/s] (analytic)."""
        return self.state(t)[1]

    def acceleration(self, t: float) -> float:
        """Acceleration d2x/dt2 [m/s^2] (analytic within a beat)."""
        return self.state(t)[2]

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised state: (x, v, a) arrays shaped like ``t`` [m, m/s, m/s^2]."""
        t = np.asarray(t, dtype=float)
        flat = t.ravel()
        if not self._irregular:
            th = flat / self._period0
            u = th - np.floor(th)
            rate = np.full_like(flat, 1.0 / self._period0)
        else:
            if flat.size:
                self._extend(float(flat.max()))
            starts = np.asarray(self._starts)
            periods = np.asarray(self._periods)
            k = np.clip(np.searchsorted(starts, flat, side="right") - 1, 0, periods.size - 1)
            u = np.where(flat < 0.0, 0.0, (flat - starts[k]) / periods[k])
            u = np.where(flat < 0.0, flat / self._period0 - np.floor(flat / self._period0), u)
            rate = np.where(flat < 0.0, 1.0 / self._period0, 1.0 / periods[k])
        g = TWO_PI * rate
        x = _eval(self._a, self._b, u, 0)
        v = _eval(self._a, self._b, u, 1) / TWO_PI * g
        a = _eval(self._a, self._b, u, 2) / TWO_PI**2 * g * g
        if self._resp_amp:
            wr = self._resp_w
            x = x + self._resp_amp * np.sin(wr * flat)
            v = v + self._resp_amp * wr * np.cos(wr * flat)
            a = a - self._resp_amp * wr * wr * np.sin(wr * flat)
        return x.reshape(t.shape), v.reshape(t.shape), a.reshape(t.shape)


@jit.kernel
def _harmonics_kernel(table, w):  # type: ignore[no-untyped-def]
    """The harmonic sums of ``HeartMotion.state`` at beat angle w (its reference loop): table
    rows (a, b, k a, k b, k² a, k² b) per harmonic k; returns (x, v, a) before the phase rate."""
    c1, s1 = math.cos(w), math.sin(w)
    ck, sk = c1, s1
    x = v = a = 0.0
    for i in range(table.shape[1]):
        x += table[0, i] * ck + table[1, i] * sk
        v += table[3, i] * ck - table[2, i] * sk
        a -= table[4, i] * ck + table[5, i] * sk
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
    return x, v, a


@jit.kernel
def _stages_kernel(table, period, resp_amp, resp_w, t, h, x, v):  # type: ignore[no-untyped-def]
    """``HeartMotion.stage_states`` of a regular rhythm (its reference loop through ``state``:
    ``_phase``'s closed form, the harmonic sums, ``_finish`` without the acceleration)."""
    g = TWO_PI * (1.0 / period)
    for i in range(x.shape[0]):
        t += h
        th = t / period
        xs, vs, _ = _harmonics_kernel(table, TWO_PI * (th - math.floor(th)))
        vs *= g
        if resp_amp:
            sr, cr = math.sin(resp_w * t), math.cos(resp_w * t)
            xs += resp_amp * sr
            vs += resp_amp * resp_w * cr
        x[i], v[i] = xs, vs
