"""Safety layer of both stations: operating states, link supervision, limits (pure, no clock).

CRTK-style states (common.messages.OperatingState):
- ENGAGED: following (the slave tracks the registered, scaled master; the console reflects f_env).
- PAUSED: the slave holds its last reference with its compliant impedance (8) still active; the
  console's master moves freely and the reflected force ramps to zero. Entered by a clutch at the
  console, by a link timeout, or when the peer is not ENGAGED.
- FAULT: an input or output was not finite; torques are zero; only an explicit reset leaves it.
- ENABLED: powered and ready, not following (after a reset).

Link loss at the slave: no fresh master sample for `link_timeout_s` -> PAUSED (hold); after a
further `retract_after_s` the held reference retracts from the tissue (along -approach axis) at
`retract_speed` up to `retract_distance`. When the link returns nothing moves until the console
re-engages (the slave needs to see the console leave ENGAGED and come back: an explicit re-engage).
Re-engaging re-indexes the master-slave mapping (as after a dVRK clutch), so the slave's reference
does not jump; it is also rate limited to `v_ref_max`.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator

from common import jit, ordered
from common.config import Frozen


class SafetyConfig(Frozen):
    """Limits and timeouts of one station (SI units)."""

    link_timeout_s: float = Field(default=0.05, gt=0.0, le=5.0, description="peer sample timeout")
    link_window_s: float = Field(
        default=10.0, gt=0.0, le=600.0, description="peer clock-offset estimate window [s]"
    )
    link_seq_jump_max: int = Field(
        default=1000, ge=1, le=10**9, description="largest seq step accepted without confirmation"
    )
    link_confirm: int = Field(
        default=3, ge=2, le=1000, description="consistent messages that confirm a new peer stream"
    )
    retract_after_s: float = Field(default=1.0, ge=0.0, le=60.0, description="hold before retract")
    retract_speed: float = Field(default=0.005, gt=0.0, le=0.1, description="[m/s]")
    retract_distance: float = Field(default=0.02, ge=0.0, le=0.2, description="[m]")
    approach_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    force_ramp_s: float = Field(default=0.5, gt=0.0, le=10.0, description="reflection ramp time")
    v_ref_max: float = Field(
        default=0.25, gt=0.0, le=5.0, description="reference speed limit [m/s]"
    )
    tau_max: float = Field(default=5.0, gt=0.0, le=500.0, description="joint torque limit [N m]")
    f_max: float = Field(default=10.0, gt=0.0, le=1000.0, description="Cartesian force limit [N]")
    f_env_alarm_n: float = Field(default=3.0, gt=0.0, le=100.0, description="f_env alarm [N]")
    force_range: float = Field(default=50.0, gt=0.0, le=1e4, description="F/T sensor range [N]")
    joint_speed_max: float = Field(
        default=50.0, gt=0.0, le=1e4, description="encoder range [rad/s]"
    )
    workspace_half: float = Field(
        default=0.15, gt=0.0, le=2.0, description="half-width of the workspace box about home [m]"
    )

    @model_validator(mode="after")
    def _window_spans_the_timeout(self) -> SafetyConfig:
        if not self.link_window_s > self.link_timeout_s:
            raise ValueError(
                f"link_window_s ({self.link_window_s:g} s) must exceed link_timeout_s "
                f"({self.link_timeout_s:g} s)"
            )
        return self


def ramp(value: float, target: float, rate: float, dt: float) -> float:
    """Move value toward target by at most rate * dt."""
    step = rate * dt
    if value < target:
        return min(target, value + step)
    return max(target, value - step)


def rate_limit(prev: np.ndarray, target: np.ndarray, v_max: float, dt: float) -> np.ndarray:
    """Move prev toward target with speed at most v_max (Euclidean), shape (k,)."""
    d = target - prev
    n = math.sqrt(ordered.total(x * x for x in d.tolist()))
    lim = v_max * dt
    return target.copy() if n <= lim else prev + d * (lim / n)


def saturate_torque(
    tau: np.ndarray, J_inv: np.ndarray | list[list[float]], tau_max: float, f_max: float
) -> np.ndarray:
    """Clip joint torques to |tau_i| <= tau_max and the Cartesian force J^-T tau to |f| <= f_max.

    Both by uniform scaling, so the direction of the command is kept. J_inv is the task inverse
    J^-1 (n, k) the controller already computed (an array or rows of floats; for k < n the
    pseudo-inverse, whose transpose gives the least-squares f of J^T f = tau).
    """
    tl = tau.tolist()
    scale = 1.0
    peak = max(map(abs, tl))
    if peak > tau_max:
        scale = tau_max / peak
    f = ordered.vecmat(tl, J_inv)  # (J^-1)^T tau
    fn = math.sqrt(ordered.total(x * x for x in f)) * scale
    if fn > f_max:
        scale *= f_max / fn
    return tau * scale if scale < 1.0 else tau


def plausible(
    reading_q: np.ndarray, reading_v: np.ndarray, force: np.ndarray, cfg: SafetyConfig
) -> bool:
    """A device reading is finite and inside the sensors' ranges (else: FAULT).

    NaN fails every comparison, so `abs(x) <= limit` also rejects NaN; inf exceeds every limit.
    """
    f_lim, v_lim = cfg.force_range, cfg.joint_speed_max
    return (
        all(abs(x) <= f_lim for x in force.tolist())
        and all(abs(x) <= v_lim for x in reading_v.tolist())
        and all(abs(x) <= 1e3 for x in reading_q.tolist())
    )


def finite(*arrays: np.ndarray | float) -> bool:
    """True when every value is finite."""
    for a in arrays:
        if isinstance(a, float):
            if not math.isfinite(a):
                return False
        elif not all(map(math.isfinite, (a if a.ndim == 1 else np.ravel(a)).tolist())):
            return False
    return True


# ---- compiled kernels (common.jit); the references are the functions above ---------------------
def saturate_torque_compiled(
    tau: np.ndarray, J_inv: np.ndarray, tau_max: float, f_max: float
) -> np.ndarray:
    """``saturate_torque`` compiled, for J_inv an (n, k) array (the compiled BRAIC's)."""
    scale = saturation_kernel(tau, J_inv, tau_max, f_max)
    return tau * scale if scale < 1.0 else tau


def plausible_compiled(
    reading_q: np.ndarray, reading_v: np.ndarray, force: np.ndarray, cfg: SafetyConfig
) -> bool:
    """``plausible`` compiled."""
    return plausible_kernel(reading_q, reading_v, force, cfg.force_range, cfg.joint_speed_max)  # type: ignore[no-any-return]


def finite_compiled(a: np.ndarray, b: np.ndarray, c: float) -> bool:
    """``finite(a, b, c)`` compiled, for two 1-D arrays and a float."""
    return finite_kernel(a, b, c)  # type: ignore[no-any-return]


def warm_kernels(n: int, k: int) -> None:
    """Call each kernel once (its first call loads or compiles)."""
    vn, vk = np.zeros(n), np.zeros(k)
    saturation_kernel(vn, np.zeros((n, k)), 1.0, 1.0)
    plausible_kernel(vn, vn, vk, 1.0, 1.0)
    finite_kernel(vn, vn, 0.0)


@jit.kernel
def saturation_kernel(tau, J_inv, tau_max, f_max):  # type: ignore[no-untyped-def]
    """The uniform scale factor of ``saturate_torque`` (1.0: no limit reached)."""
    n, k = J_inv.shape
    scale, peak = 1.0, 0.0
    for i in range(n):
        peak = max(peak, abs(tau[i]))
    if peak > tau_max:
        scale = tau_max / peak
    ss = 0.0
    for j in range(k):
        f = 0.0
        for i in range(n):
            f += J_inv[i, j] * tau[i]  # (J^-1)^T tau
        ss += f * f
    fn = math.sqrt(ss) * scale
    if fn > f_max:
        scale *= f_max / fn
    return scale


@jit.kernel
def plausible_kernel(q, v, force, f_lim, v_lim):  # type: ignore[no-untyped-def]
    """``plausible``: NaN fails each comparison, inf exceeds each limit."""
    for x in force:
        if not abs(x) <= f_lim:
            return False
    for x in v:
        if not abs(x) <= v_lim:
            return False
    for x in q:
        if not abs(x) <= 1e3:
            return False
    return True


@jit.kernel
def finite_kernel(a, b, c):  # type: ignore[no-untyped-def]
    """``finite(a, b, c)`` for 1-D arrays a, b and a float c."""
    for x in a:
        if not math.isfinite(x):
            return False
    for x in b:
        if not math.isfinite(x):
            return False
    return math.isfinite(c)
