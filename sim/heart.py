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

Beat-to-beat variability (HRV)
------------------------------
Beat k lasts ``T_k = T0 (1 + hrv_fraction * u_k)`` with ``u_k ~ U[-1, 1]`` i.i.d., drawn from a
generator seeded once from the ``rng`` given to the constructor. The phase is continuous and
advances at the constant rate ``1/T_k`` within beat k, so within a beat position, velocity and
acceleration are exact analytic derivatives. Beats start at the zero-velocity minimum, so
position and velocity are continuous across beats; acceleration jumps there by a fraction of
about ``2 * hrv_fraction`` of its (small) value. Before t = 0 the nominal period is used.

Respiration
-----------
``x_resp(t) = (respiration_mm / 2) * sin(2 pi respiration_hz t)``, added to the cardiac motion.
``excursion_mm`` is the peak-to-peak of the cardiac part alone.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.special import ive

__all__ = ["HeartConfig", "HeartMotion", "mitral_annulus_coefficients", "MITRAL_PULSES"]

TWO_PI = 2.0 * math.pi

# (area A_j, centre mu_j [beat fraction], concentration kappa_j) of the velocity pulses.
MITRAL_PULSES: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.16, 12.0),  # systolic s'
    (-0.7, 0.46, 40.0),  # early diastolic e'
    (-0.3, 0.88, 40.0),  # atrial kick a'
)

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
        phase = TWO_PI * mu * k
        b += c * np.cos(phase)
        a -= c * np.sin(phase)
    return a, b


def _eval(a: np.ndarray, b: np.ndarray, u: np.ndarray, order: int) -> np.ndarray:
    """d^order f / du^order of the series (a, b) at beat phases u (vectorised)."""
    k = np.arange(1, a.size + 1, dtype=float)
    w = TWO_PI * np.multiply.outer(u, k)
    c, s = np.cos(w), np.sin(w)
    g = (TWO_PI * k) ** order
    # Derivatives rotate (cos, sin) by 90 degrees each order.
    rot = [(a, b), (b, -a), (-a, -b), (-b, a)][order % 4]
    return c @ (rot[0] * g) + s @ (rot[1] * g)


def _refine_extremum(a: np.ndarray, b: np.ndarray, u0: float) -> float:
    """Newton on f'(u) = 0 from a grid point; returns the refined phase."""
    u = u0
    for _ in range(20):
        d1 = float(_eval(a, b, np.array([u]), 1)[0])
        d2 = float(_eval(a, b, np.array([u]), 2)[0])
        step = d1 / d2
        u -= step
        if abs(step) < 1e-15:
            break
    return u


def _shift(a: np.ndarray, b: np.ndarray, u_star: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of g(u) = f(u + u_star)."""
    kp = TWO_PI * u_star * np.arange(1, a.size + 1)
    c, s = np.cos(kp), np.sin(kp)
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
        self._resp_amp = 0.5e-3 * config.respiration_mm
        self._resp_w = TWO_PI * config.respiration_hz
        # Beat sequence (only used when hrv_fraction > 0).
        self._beat_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        self._starts: list[float] = [0.0]  # beat k starts at _starts[k]
        self._periods: list[float] = []
        self._last = 0  # cached beat index for sequential queries

    @staticmethod
    def _normalised_coefficients(config: HeartConfig) -> tuple[np.ndarray, np.ndarray]:
        a, b = mitral_annulus_coefficients(config.harmonics)
        grid = np.arange(4096) / 4096.0
        x = _eval(a, b, grid, 0)
        u_min = _refine_extremum(a, b, float(grid[np.argmin(x)]))
        u_max = _refine_extremum(a, b, float(grid[np.argmax(x)]))
        x_min = float(_eval(a, b, np.array([u_min]), 0)[0])
        x_max = float(_eval(a, b, np.array([u_max]), 0)[0])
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
        h = self.config.hrv_fraction
        while self._starts[-1] <= t:
            u = self._beat_rng.uniform(-1.0, 1.0, _BEAT_CHUNK)
            for p in (self._period0 * (1.0 + h * u)).tolist():
                self._periods.append(p)
                self._starts.append(self._starts[-1] + p)

    def beat_starts(self, t_end: float) -> np.ndarray:
        """Start times [s] of all beats that start in [0, t_end]."""
        if self.config.hrv_fraction == 0.0:
            return np.arange(0.0, t_end + 1e-12, self._period0)
        self._extend(t_end)
        s = np.asarray(self._starts)
        return s[s <= t_end]

    def _phase(self, t: float) -> tuple[float, float]:
        """Beat phase fraction in [0, 1) and phase rate [1/s] at time t."""
        if self.config.hrv_fraction == 0.0 or t < 0.0:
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
        if self.config.hrv_fraction == 0.0:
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
