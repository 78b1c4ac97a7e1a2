"""The human operator at the master: a scripted surgeon's hand holding the stylus.

The paper's experiments have a person move the PHANToM in the x-y plane, touch the beating
tissue, hold a stapling force, and let go (Figs. 5-6). This module stands in for that person.
Each 1 ms step it returns the hand's muscular force on the handle (world frame, N):

    f_hand = k_h (x_intent - x) + c_h (v_intent - v)

the passive arm impedance about an intended hand position (van Beek et al. 2015: 135 N/m,
6.5 N·s/m, 0.55 kg). The hand *mass* is not integrated here: the MuJoCo scene welds a 0.55 kg
hand body (``hand_mass_kg``) to the handle and this model supplies only the muscle force.

Felt-force sign convention
--------------------------
``felt_force`` given to :meth:`Surgeon.step` is the force vector (3,) [N, world] that the
device's handle applies to the hand. The scalar the surgeon regulates is

    f_felt = -felt_force · approach_axis

so ``f_felt > 0`` means the device pushes the hand back, against the approach direction.

Task script (phases, exposed as :attr:`Surgeon.phase`)
------------------------------------------------------
``approach``  intent still for ``start_delay_s`` (or, with ``probe_amplitude_m`` = A != 0, moving
              out and in along the axis by (A/2)(1 - cos(2 pi t / probe_period_s)) for the whole
              periods that fit in it, as a surgeon works a new instrument through its trocar:
              the free motion in both directions that common.trocar identifies friction
              from), then a minimum-jerk move of
              ``approach_distance_m`` along ``approach_axis`` plus ``lateral_offset_m`` (so x and
              y both move, as in Fig. 5) over ``approach_s``; then it creeps on along the axis at
              ``creep_speed_m_s``. From ``CREEP_ARM_S`` (1 s) after the move it ends when the
              *perceived* (delayed, filtered) felt force rises by ``contact_threshold_n`` over its
              value at that moment (the free-motion feel of the device); if that has not happened by ``contact_timeout_s`` the
              surgeon gives up and retracts (``hold_window`` stays ``None``).
``contact``   force regulation (below) has started. Ends when the surgeon judges the force
              steady: at least ``settle_s`` after contact, the perceived force averaged over
              the last ``settle_window_s`` is within ``settle_band_fraction`` of the target;
              at the latest ``settle_max_s`` after contact. (With a heavy rendered master the
              free-space felt force - inertia, damping, the k_m spring - can exceed the 0.2 N
              threshold, so ``contact`` may start before the tool touches; regulation then
              pushes on at ~K_i * target until it does, and this gate keeps that transient
              out of the hold window.)
``hold``      stapling: regulation continues for ``hold_s``; ``hold_window`` is known from
              its start: ``(t_hold, t_hold + hold_s)``.
``retract``   minimum-jerk move of ``retract_distance_m`` back along ``-approach_axis`` over
              ``retract_s``.
``idle``      (sessions, ``cycles`` > 1) intent held still for ``idle_s`` after a retract.
``reposition`` (sessions) the clutch pedal pressed (:attr:`Surgeon.pedal`): a minimum-jerk move
              of the intent back to its start position over ``reposition_s`` (the master moves,
              the slave holds), then the pedal is released and the next cycle's ``approach``
              begins; its times (start delay, move, creep, contact timeout) count from there.
``done``      intent held still (after the last cycle).

Force regulation (contact and hold)
-----------------------------------
The surgeon perceives ``f_p = B(s) e^{-s tau} f_felt``: the felt force delayed by ``tau =
reaction_delay_s`` (a delay line of whole steps) and low-passed by ``B``, a 2nd-order
Butterworth with cut-off ``bandwidth_hz`` (bilinear transform, pre-warped). Butterworth rather
than 1st order because the heart (1.17 Hz at 70 bpm) sits just above the 1 Hz bandwidth: it
gives -4.6 dB at 1.17 Hz and -40 dB/decade above, versus -3.7 dB and -20 dB/decade for a 1st
order. The intent along the axis moves by integral action:

    d/dt (x_intent · axis) = K_i (target_felt_force_n - f_p),   K_i = regulation_gain_m_per_ns

Gain choice. Quasi-statically the felt force is f = k_eff (x_intent - x_contact) with k_eff the
hand stiffness in series with whatever the device renders, so k_eff <= k_h = 135 N/m for any
passive device. The loop is L(s) = K_i k_eff B(s) e^{-s tau} / s, crossover w_c ~ K_i k_eff.
With K_i = 0.01 m/(N·s) and the worst case k_eff = k_h: w_c = 1.35 rad/s, phase margin 57 deg,
gain margin 8.8 dB (phase crossover 3.54 rad/s); for the 300 N/m toy wall of the tests
(k_eff = 93 N/m) w_c = 0.93 rad/s, phase margin 67 deg, gain margin 12 dB.
tests/sim/test_surgeon.py recomputes these margins, checks the closed-loop response to a
felt-force disturbance against |C/(1+CP)|, and shows that a 6x larger gain goes unstable.
The loop settles with a time constant of ~1 s, matching a human's ~1 Hz force bandwidth; the
contact -> hold gate (at least ``settle_s`` = 3 s, then a steady 1 s mean) keeps the transient
out of the hold window.

Caveat: the bound k_eff <= k_h is quasi-static. A device with a lightly damped mode near
1-4 rad/s (e.g. a heavy rendered master mass) raises |L| there and erodes the gain margin, so
check the margin for the real plant and lower K_i if needed. The tests also close the loop
through an idealised Table 1 teleoperator (master model (9) with m_m = 16 kg, slave model (8),
300 N/m tissue): it is stable, with a felt-force std in hold of ~0.03 N on a still heart and
~0.09 N on a beating one.

Target: the surgeon aims to *feel* k_f × 1 N (``target_felt_force_n`` = 2 N for k_f = 2 in
Tables 1-2), i.e. ~1 N on the tissue, the useful force of FACTS (perforation starts at 2.9 N).

Manual motion compensation (Sec. 6.3)
-------------------------------------
With ``manual_compensation`` = g > 0 and a ``sight`` (the tissue's displacement along the axis,
a function of time), the surgeon also tries to move the hand with the beating tissue, as the
paper's operator does under DFR ("trying to have the same motion in his hand"): in contact and
hold the intent gains g (s_seen - s_seen(contact)) along the axis, where s_seen is the tissue
motion seen with the reaction delay and through the same 1 Hz perception low-pass (FACTS: the
voluntary tracking bandwidth is ~1 Hz; a human cannot follow the heartbeat). g = 1/k_p would
hold the tool still on the tissue if the hand could follow. After the hold the compensation is
frozen where it is.

Tremor
------
Physiological tremor, ``tremor_rms_m`` RMS per axis (50 µm), band ``[tremor_low_hz,
tremor_high_hz]`` (8-12 Hz), added to the intent on all three axes: for each axis a sum of
``tremor_components`` sinusoids of equal amplitude ``rms * sqrt(2/N)``, one per equal sub-band,
each frequency drawn uniformly in the middle half of its sub-band (so no two are closer than
half a sub-band and the RMS over a few seconds is close to nominal) with a uniform random
phase. Exactly in band, deterministic for a seed, and with an exact analytic velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from common import jit, ordered
from common.errors import ConfigError

__all__ = [
    "SurgeonConfig",
    "Surgeon",
    "Tremor",
    "ButterworthLowPass",
    "min_jerk",
    "PHASES",
    "SESSION_PHASES",
]

PHASES: tuple[str, ...] = ("approach", "contact", "hold", "retract", "done")  # one task
SESSION_PHASES: tuple[str, ...] = ("idle", "reposition")  # between the cycles of a session
CREEP_ARM_S = 1.0  # [s] after the approach move, before contact sensing is armed

Vec3 = tuple[float, float, float]


class SurgeonConfig(BaseModel):
    """Hand impedance, human force loop, tremor and task script of the simulated surgeon."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # Hand/arm passive impedance (van Beek et al. 2015).
    hand_mass_kg: float = Field(
        0.55, gt=0.0, le=5.0, description="Hand mass [kg]; for the scene's hand body only."
    )
    hand_damping_ns_per_m: float = Field(
        6.5, ge=0.0, le=200.0, description="Hand damping c_h [N·s/m]."
    )
    hand_stiffness_n_per_m: float = Field(
        135.0, gt=0.0, le=5000.0, description="Hand stiffness k_h about the intent [N/m]."
    )
    # Human force-regulation loop.
    reaction_delay_s: float = Field(
        0.2, ge=0.0, le=1.0, description="Delay of the perceived felt force [s]."
    )
    bandwidth_hz: float = Field(
        1.0, gt=0.0, le=10.0, description="Cut-off of the perception low-pass [Hz]."
    )
    regulation_gain_m_per_ns: float = Field(
        0.01, gt=0.0, le=0.2, description="Integral gain K_i of the force loop [m/(N·s)]."
    )
    target_felt_force_n: float = Field(
        2.0, gt=0.0, le=10.0, description="Felt force aimed for in hold: k_f × 1 N [N]."
    )
    contact_threshold_n: float = Field(
        0.2, gt=0.0, le=5.0, description="Perceived felt force that signals contact [N]."
    )
    # Tremor.
    tremor_low_hz: float = Field(8.0, gt=0.0, le=100.0, description="Tremor band low edge [Hz].")
    tremor_high_hz: float = Field(12.0, gt=0.0, le=100.0, description="Tremor band high edge [Hz].")
    tremor_rms_m: float = Field(
        50e-6, ge=0.0, le=1e-3, description="Tremor RMS of the intent, per axis [m]."
    )
    tremor_components: int = Field(8, ge=1, le=64, description="Sinusoids per axis [-].")
    # Task script.
    approach_axis: Vec3 = Field(
        (1.0, 0.0, 0.0), description="Unit approach direction, world frame [-]."
    )
    start_delay_s: float = Field(1.0, ge=0.0, le=60.0, description="Still time at start [s].")
    approach_s: float = Field(3.0, gt=0.0, le=60.0, description="Min-jerk approach time [s].")
    approach_distance_m: float = Field(
        0.06, gt=0.0, le=0.5, description="Approach distance along the axis [m]."
    )
    lateral_offset_m: Vec3 = Field(
        (0.0, 0.01, 0.0), description="Extra offset of the approach move, world [m]."
    )
    probe_amplitude_m: float = Field(
        0.0,
        ge=-0.1,
        le=0.1,
        description="Stroke A along the axis during the start delay (< 0: back first); 0 = none [m].",
    )
    probe_period_s: float = Field(2.0, gt=0.0, le=60.0, description="Period of the stroke [s].")
    creep_speed_m_s: float = Field(
        0.005, gt=0.0, le=0.1, description="Speed along the axis after the approach [m/s]."
    )
    contact_timeout_s: float = Field(
        15.0, gt=0.0, le=600.0, description="Time by which contact must occur, from t=0 [s]."
    )
    settle_s: float = Field(3.0, ge=0.0, le=60.0, description="Minimum contact duration [s].")
    settle_window_s: float = Field(
        1.0, gt=0.0, le=10.0, description="Averaging window of the steadiness judgement [s]."
    )
    settle_band_fraction: float = Field(
        0.1, gt=0.0, le=1.0, description="Steady when the window mean is this close [-]."
    )
    settle_max_s: float = Field(
        10.0, ge=0.0, le=120.0, description="Maximum contact duration before hold [s]."
    )
    hold_s: float = Field(20.0, gt=0.0, le=600.0, description="Hold (stapling) duration [s].")
    retract_s: float = Field(3.0, gt=0.0, le=60.0, description="Min-jerk retract time [s].")
    retract_distance_m: float = Field(
        0.03, ge=0.0, le=0.5, description="Retract distance back along the axis [m]."
    )
    # Sessions: the task repeated, with idle periods and a clutched reposition between cycles.
    cycles: int = Field(
        1, ge=1, le=10000, description="Task cycles (approach ... retract) in a run [-]."
    )
    idle_s: float = Field(5.0, ge=0.0, le=600.0, description="Still time after a retract [s].")
    reposition_s: float = Field(
        3.0, gt=0.0, le=60.0, description="Clutched min-jerk move back to the start [s]."
    )
    # Sec. 6.3: under direct force reflection the surgeon must move the hand with the heart.
    manual_compensation: float = Field(
        0.0,
        ge=0.0,
        le=10.0,
        description="Gain of the hand's motion on the tissue motion it sees, in contact and "
        "hold (1/k_p holds the tool still on the tissue under DFR); 0 = none [-].",
    )
    # A recorded input (sim.replay) played back in place of this script.
    replay: str | None = Field(
        None,
        description="A recorded surgeon input file (bht console --record-input) replayed "
        "instead of the script; the other keys are then unused.",
    )

    @field_validator("approach_axis")
    @classmethod
    def _unit_axis(cls, v: Vec3) -> Vec3:
        n = math.sqrt(ordered.total(c * c for c in v))
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"approach_axis must be a unit vector, got norm {n:.6g}")
        return v

    @field_validator("tremor_high_hz")
    @classmethod
    def _band_order(cls, v: float, info: ValidationInfo) -> float:
        low = info.data.get("tremor_low_hz")
        if low is not None and v <= low:
            raise ValueError(f"tremor_high_hz ({v}) must exceed tremor_low_hz ({low})")
        return v

    @field_validator("contact_threshold_n")
    @classmethod
    def _threshold_below_target(cls, v: float, info: ValidationInfo) -> float:
        target = info.data.get("target_felt_force_n")
        if target is not None and v >= target:
            raise ValueError(
                f"contact_threshold_n ({v}) must be below target_felt_force_n ({target})"
            )
        return v

    @field_validator("settle_max_s")
    @classmethod
    def _max_after_min(cls, v: float, info: ValidationInfo) -> float:
        low = info.data.get("settle_s")
        if low is not None and v < low:
            raise ValueError(f"settle_max_s ({v}) must be at least settle_s ({low})")
        return v

    @field_validator("contact_timeout_s")
    @classmethod
    def _timeout_after_approach(cls, v: float, info: ValidationInfo) -> float:
        end = info.data.get("start_delay_s", 0.0) + info.data.get("approach_s", 0.0)
        if v <= end:
            raise ValueError(
                f"contact_timeout_s ({v}) must exceed start_delay_s + approach_s ({end})"
            )
        return v


def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk (s, ds/dtau) with s = 10 tau^3 - 15 tau^4 + 6 tau^5; tau clipped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class ButterworthLowPass:
    """2nd-order Butterworth low-pass, bilinear transform pre-warped at the cut-off (DF-II T)."""

    def __init__(self, cutoff_hz: float, dt: float, initial: float = 0.0) -> None:
        k = math.tan(math.pi * cutoff_hz * dt)
        norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
        self.b0 = k * k * norm
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (k * k - 1.0) * norm
        self.a2 = (1.0 - math.sqrt(2.0) * k + k * k) * norm
        # State for a steady input `initial` (unit DC gain).
        self._z1 = initial * (1.0 - self.b0)
        self._z2 = initial * (self.b2 - self.a2)
        self.y = initial

    def update(self, x: float) -> float:
        """Filter one sample; returns the output."""
        y = self.b0 * x + self._z1
        self._z1 = self.b1 * x - self.a1 * y + self._z2
        self._z2 = self.b2 * x - self.a2 * y
        self.y = y
        return y


class Tremor:
    """Band-limited tremor offset (3,) [m] of the intended hand position; see module doc."""

    def __init__(self, config: SurgeonConfig, rng: np.random.Generator) -> None:
        n = config.tremor_components
        width = (config.tremor_high_hz - config.tremor_low_hz) / n
        jitter = 0.25 + 0.5 * rng.random((3, n))
        self.freqs_hz = config.tremor_low_hz + (np.arange(n) + jitter) * width  # (3, n)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, (3, n))  # (3, n)
        self.amplitude_m = config.tremor_rms_m * math.sqrt(2.0 / n)
        self._w = 2.0 * math.pi * self.freqs_hz
        self._aw = self.amplitude_m * self._w
        # Per axis (w, phase, a w) of each component as Python floats, for offset_floats.
        self._axes = [
            tuple(zip(w, p, aw, strict=True))
            for w, p, aw in zip(
                self._w.tolist(), self.phases.tolist(), self._aw.tolist(), strict=True
            )
        ]
        self._compiled = jit.enabled()  # BHT_KERNELS (common.jit)
        if self._compiled:  # load (or compile) the kernel now, not on the first step
            _tremor_kernel(self._w, self.phases, self._aw, self.amplitude_m, 0.0)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,) [m], velocity (3,) [m/s]) of the tremor at time t [s]."""
        arg = self._w * t + self.phases
        return self.amplitude_m * np.sin(arg).sum(axis=1), (self._aw * np.cos(arg)).sum(axis=1)

    def offset_floats(self, t: float) -> tuple[Sequence[float], Sequence[float]]:
        """``offset(t)`` as two sequences of 3 Python floats (the surgeon's per-step form)."""
        if self._compiled:  # the loop below, compiled
            pv = _tremor_kernel(self._w, self.phases, self._aw, self.amplitude_m, t)
            return pv[:3], pv[3:]
        pos, vel = [], []
        for comps in self._axes:
            sp = sv = 0.0
            for w, p, aw in comps:
                arg = w * t + p
                sp += math.sin(arg)
                sv += aw * math.cos(arg)
            pos.append(self.amplitude_m * sp)
            vel.append(sv)
        return pos, vel


class Surgeon:
    """Scripted surgeon's hand; call :meth:`step` once per ``dt`` with increasing ``t``.

    ``rng`` is used only in the constructor (tremor draws). The delay line counts steps, so the
    reaction delay is ``round(reaction_delay_s / dt)`` steps; the task script uses ``t``.
    """

    def __init__(
        self,
        config: SurgeonConfig,
        rng: np.random.Generator,
        dt: float,
        start_position: np.ndarray,
        sight: Callable[[float], float] | None = None,
    ) -> None:
        """sight: the tissue displacement [m] along the approach axis at time t, for
        ``manual_compensation`` (None: the surgeon does not compensate)."""
        if not (0.0 < dt <= 0.01):
            raise ConfigError(f"dt must be in (0, 0.01] s, got {dt!r}")
        if config.tremor_high_hz >= 0.5 / dt:
            raise ConfigError(
                f"tremor_high_hz ({config.tremor_high_hz}) must be below the Nyquist "
                f"frequency 0.5/dt ({0.5 / dt})"
            )
        start = np.asarray(start_position, dtype=float)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ConfigError(f"start_position must be a finite (3,) array, got {start_position!r}")
        self.config = config
        self.dt = dt
        # 3-vectors are lists of Python floats inside the step (cheaper than tiny arrays).
        axis = np.asarray(config.approach_axis, dtype=float)  # (3,)
        self._axis: list[float] = axis.tolist()
        self._move: list[float] = (
            config.approach_distance_m * axis + np.asarray(config.lateral_offset_m)
        ).tolist()
        self._tremor = Tremor(config, rng)
        self._axis_a = axis.copy()  # the axis as an array, for _hand_kernel
        if self._tremor._compiled:  # load (or compile) the kernel now, not on the first step
            z = np.zeros(3)
            tr = self._tremor
            _hand_kernel(tr._w, tr.phases, tr._aw, tr.amplitude_m, 0.0, z, z, z, z, z, 0.0, 0.0,
                         0.0, 0.0, np.empty(3), np.empty(3))  # fmt: skip
        n_delay = int(round(config.reaction_delay_s / dt))
        self._delay = [0.0] * n_delay  # ring buffer of f_felt, oldest at _head
        self._head = 0
        self._lpf = ButterworthLowPass(config.bandwidth_hz, dt)
        self._window = [0.0] * max(1, int(round(config.settle_window_s / dt)))  # f_p history
        self._w_head = 0
        self._w_sum = 0.0
        self._phase = "approach"
        self._t_phase = 0.0  # when the current phase started [s]
        self._anchor: list[float] = start.tolist()  # base intent when the phase started (3,)
        self._base: list[float] = start.tolist()  # intent without tremor (3,)
        self._base_vel: list[float] = [0.0, 0.0, 0.0]
        self._intent: list[float] = start.tolist()
        self._start: list[float] = start.tolist()  # where each cycle's approach begins (3,)
        self._cycle = 0  # task cycles completed (retracts finished)
        self._hold_window: tuple[float, float] | None = None
        self._hold_windows: list[tuple[float, float]] = []
        self._baseline: float | None = None  # perceived force when contact sensing is armed [N]
        self._sight = sight if config.manual_compensation > 0.0 else None
        self._sight_lpf = ButterworthLowPass(config.bandwidth_hz, dt)
        self._comp = 0.0  # manual compensation along the axis [m]
        self._comp_vel = 0.0
        self._seen0: float | None = None  # seen tissue position when contact began [m]
        self.felt_n = 0.0  # f_felt at the last step [N]
        self.perceived_n = 0.0  # f_p at the last step [N]

    # -- telemetry -----------------------------------------------------------------------
    @property
    def phase(self) -> str:
        """Current task phase, one of PHASES or SESSION_PHASES."""
        return self._phase

    @property
    def hold_window(self) -> tuple[float, float] | None:
        """(t_start, t_end) [s] of the first hold phase, known from its start; else None."""
        return self._hold_window

    @property
    def hold_windows(self) -> list[tuple[float, float]]:
        """(t_start, t_end) [s] of every hold phase begun so far (a session has several)."""
        return list(self._hold_windows)

    @property
    def pedal(self) -> bool:
        """True while the surgeon holds the clutch pedal (the reposition phase)."""
        return self._phase == "reposition"

    @property
    def intent(self) -> np.ndarray:
        """Intended hand position (3,) [m], tremor included."""
        return np.array(self._intent)

    # -- one step ------------------------------------------------------------------------
    def step(
        self, t: float, handle_pos: np.ndarray, handle_vel: np.ndarray, felt_force: np.ndarray
    ) -> np.ndarray:
        """Muscle force (3,) [N] on the handle at time t [s].

        handle_pos, handle_vel: (3,) [m, m/s] world; felt_force: (3,) [N], force of the handle
        on the hand (see module doc for the sign of the felt scalar).
        """
        cfg = self.config
        fx, fy, fz = np.asarray(felt_force, dtype=float).tolist()
        ax, ay, az = self._axis
        f_felt = -(0 + fx * ax + fy * ay + fz * az)  # = -sum(map(mul, ...)), the same order
        f_delayed = self._delay_push(f_felt)
        f_p = self._lpf.update(f_delayed)
        self.felt_n, self.perceived_n = f_felt, f_p
        self._w_sum += f_p - self._window[self._w_head]
        self._window[self._w_head] = f_p
        self._w_head = (self._w_head + 1) % len(self._window)
        self._advance_phase(t, f_delayed)

        ph = self._phase
        if ph == "approach":
            self._approach(t)
        elif ph in ("contact", "hold"):
            rate = cfg.regulation_gain_m_per_ns * (cfg.target_felt_force_n - f_p)
            base, base_vel, dt = [], [], self.dt
            for b, a in zip(self._base, self._axis, strict=True):
                bv = rate * a
                base_vel.append(bv)
                base.append(b + bv * dt)
            self._base, self._base_vel = base, base_vel
        elif ph == "retract":
            s, ds = min_jerk((t - self._t_phase) / cfg.retract_s)
            back = [-cfg.retract_distance_m * a for a in self._axis]
            self._base = [a + s * b for a, b in zip(self._anchor, back, strict=True)]
            self._base_vel = [(ds / cfg.retract_s) * b for b in back]
        elif ph == "reposition":
            s, ds = min_jerk((t - self._t_phase) / cfg.reposition_s)
            back = [b - a for a, b in zip(self._anchor, self._start, strict=True)]
            self._base = [a + s * b for a, b in zip(self._anchor, back, strict=True)]
            self._base_vel = [(ds / cfg.reposition_s) * b for b in back]
        else:
            self._base_vel = [0.0, 0.0, 0.0]

        if self._sight is not None:
            self._compensate(t, ph)
        k_h, c_h = cfg.hand_stiffness_n_per_m, cfg.hand_damping_ns_per_m
        tr = self._tremor
        if tr._compiled:  # the tremor and the loop below in one kernel
            out, intent_a = np.empty(3), np.empty(3)
            _hand_kernel(tr._w, tr.phases, tr._aw, tr.amplitude_m, t, np.array(self._base),
                         np.asarray(handle_pos, dtype=float), np.array(self._base_vel),
                         np.asarray(handle_vel, dtype=float), self._axis_a, self._comp,
                         self._comp_vel, k_h, c_h, intent_a, out)  # fmt: skip
            self._intent = intent_a.tolist()
            return out
        tremor_pos, tremor_vel = tr.offset_floats(t)
        intent, force = [], []  # intent = base + tremor; k_h (intent - x) + c_h (v_intent - v)
        comp, comp_v = self._comp, self._comp_vel
        for b, tp, x, bv, tv, v, a in zip(
            self._base,
            tremor_pos,
            np.asarray(handle_pos, dtype=float).tolist(),
            self._base_vel,
            tremor_vel,
            np.asarray(handle_vel, dtype=float).tolist(),
            self._axis,
            strict=True,
        ):
            i = b + tp + comp * a
            intent.append(i)
            force.append(k_h * (i - x) + c_h * (bv + tv + comp_v * a - v))
        self._intent = intent
        return np.array(force)

    def _compensate(self, t: float, phase: str) -> None:
        """Manual motion compensation (module doc): the seen tissue motion, delayed and low-passed,
        times the gain, relative to where it was seen when contact began."""
        cfg = self.config
        seen = self._sight_lpf.update(self._sight(t - cfg.reaction_delay_s))  # type: ignore[misc]
        if phase in ("contact", "hold"):
            if self._seen0 is None:
                self._seen0 = seen
            comp = cfg.manual_compensation * (seen - self._seen0)
            self._comp_vel = (comp - self._comp) / self.dt
            self._comp = comp
        else:
            self._comp_vel = 0.0
            if phase == "approach":
                self._seen0 = None  # a new cycle's contact sets its own reference

    def _delay_push(self, f: float) -> float:
        """Push f into the delay line; return the value from reaction_delay steps ago."""
        if not self._delay:
            return f
        old = self._delay[self._head]
        self._delay[self._head] = f
        self._head = (self._head + 1) % len(self._delay)
        return old

    def _enter(self, phase: str, t: float) -> None:
        self._phase = phase
        self._t_phase = t
        self._anchor = list(self._base)

    def _advance_phase(self, t: float, f_delayed: float) -> None:
        cfg = self.config
        ph = self._phase
        if ph == "approach":
            # Contact is sensed only while creeping, from 1 s after the approach move: during the
            # still start, the move and its settling (the percept lags by the reaction delay and
            # the 1 Hz filter) the surgeon expects to feel the device (start-up transient,
            # inertia of a heavy rendered master) and does not mistake it for tissue.
            # The threshold is on the rise over the free-motion feel at arming (the rendered
            # spring and damper of the master are felt while creeping too).
            t_cycle = t - self._t_phase  # the first cycle's approach starts at t = 0
            creeping = t_cycle >= cfg.start_delay_s + cfg.approach_s + CREEP_ARM_S
            if creeping and self._baseline is None:
                self._baseline = self.perceived_n
            if creeping and self.perceived_n - self._baseline > cfg.contact_threshold_n:
                self._enter("contact", t)
            elif t_cycle >= cfg.contact_timeout_s:
                self._enter("retract", t)
        elif ph == "contact" and self._settled(t):
            self._enter("hold", t)
            window = (t, t + cfg.hold_s)
            self._hold_windows.append(window)
            if self._hold_window is None:
                self._hold_window = window
        elif ph == "hold" and t >= self._hold_windows[-1][1]:
            self._enter("retract", t)
        elif ph == "retract" and t >= self._t_phase + cfg.retract_s:
            self._cycle += 1
            self._enter("done" if self._cycle >= cfg.cycles else "idle", t)
        elif ph == "idle" and t >= self._t_phase + cfg.idle_s:
            self._enter("reposition", t)
        elif ph == "reposition" and t >= self._t_phase + cfg.reposition_s:
            self._enter("approach", t)
            self._baseline = None  # contact sensing re-arms from this cycle's free-motion feel

    def _settled(self, t: float) -> bool:
        """Contact -> hold gate: steady perceived force, within [settle_s, settle_max_s]."""
        cfg = self.config
        elapsed = t - self._t_phase
        if elapsed >= cfg.settle_max_s:
            return True
        if elapsed < max(cfg.settle_s, cfg.settle_window_s):
            return False
        mean = self._w_sum / len(self._window)
        return abs(mean - cfg.target_felt_force_n) <= cfg.settle_band_fraction * (
            cfg.target_felt_force_n
        )

    def _approach(self, t: float) -> None:
        cfg = self.config
        t_move = t - self._t_phase - cfg.start_delay_s
        s, ds = min_jerk(t_move / cfg.approach_s)
        self._base = [a + s * m for a, m in zip(self._anchor, self._move, strict=True)]
        self._base_vel = [(ds / cfg.approach_s) * m for m in self._move]
        t_probe, w = t_move + cfg.start_delay_s, 2.0 * math.pi / cfg.probe_period_s
        probing = t_probe < cfg.probe_period_s * math.floor(cfg.start_delay_s / cfg.probe_period_s)
        if cfg.probe_amplitude_m != 0.0 and probing:
            amp = 0.5 * cfg.probe_amplitude_m
            x, xd = amp * (1.0 - math.cos(w * t_probe)), amp * w * math.sin(w * t_probe)
            self._base = [b + x * a for b, a in zip(self._base, self._axis, strict=True)]
            self._base_vel = [xd * a for a in self._axis]
        extra = t_move - cfg.approach_s
        if extra > 0.0:  # creep on along the axis until contact or timeout
            creep = cfg.creep_speed_m_s * extra
            self._base = [b + creep * a for b, a in zip(self._base, self._axis, strict=True)]
            self._base_vel = [cfg.creep_speed_m_s * a for a in self._axis]


@jit.kernel
def _tremor_kernel(w, phases, aw, amplitude, t):  # type: ignore[no-untyped-def]
    """``Tremor.offset_floats`` (its reference loop): (3, n) tables -> (x, y, z, vx, vy, vz)."""
    out = np.empty(6)
    for j in range(3):
        sp = sv = 0.0
        for i in range(w.shape[1]):
            arg = w[j, i] * t + phases[j, i]
            sp += math.sin(arg)
            sv += aw[j, i] * math.cos(arg)
        out[j] = amplitude * sp
        out[3 + j] = sv
    return (out[0], out[1], out[2], out[3], out[4], out[5])


@jit.kernel
def _hand_kernel(w, phases, aw, amplitude, t, base, x, base_vel, v, axis, comp, comp_v, k_h, c_h,  # type: ignore[no-untyped-def]
                 intent, force):  # fmt: skip
    """The end of ``Surgeon.step`` (its reference loop, with ``Tremor.offset_floats``): intent =
    base + tremor + comp axis and the muscle force k_h (intent - x) + c_h (v_intent - v), (3,)
    each, into intent and force."""
    tr = _tremor_kernel(w, phases, aw, amplitude, t)
    for i in range(3):
        xi = base[i] + tr[i] + comp * axis[i]
        intent[i] = xi
        force[i] = k_h * (xi - x[i]) + c_h * (base_vel[i] + tr[3 + i] + comp_v * axis[i] - v[i])
