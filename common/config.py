"""Configuration models of the control core (pydantic v2, frozen, unknown fields rejected, SI units).

The paper (Sharifi et al. 2018) fixes the impedance parameters of Tables 1-2 and Sec. 6.2 but gives no
values for the BRAIC gains eta_1, eta_2, eta_3, H, gamma and mu_hat(0); ours are chosen and justified in
docs/gains.md and kept in the presets below.
"""

from __future__ import annotations

import copy
import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from common.errors import ConfigError

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
# A scalar (same on every task axis) or one value per Cartesian task axis.


def _as_tuple(v: object) -> object:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (float(v),)
    if isinstance(v, list):
        return tuple(v)
    return v


PerAxis = Annotated[tuple[PositiveFloat, ...], BeforeValidator(_as_tuple), Field(min_length=1)]


class Frozen(BaseModel):
    """Base: immutable, no unknown fields, no NaN/Inf.

    A nested model given as a partial dict updates that field's *default*, not the nested class's
    defaults: with ``safety: SafetyConfig = MASTER_SAFETY``, ``{"safety": {"link_timeout_s": 0.15}}``
    keeps the master's torque and force limits (it once silently fell back to the generic ones).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _partial_dicts_update_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for name, field in cls.model_fields.items():
            value, default = out.get(name), field.default
            if isinstance(value, dict) and isinstance(default, BaseModel):
                out[name] = deep_merge(default.model_dump(), value)
        return out


def deep_merge(base: dict, extra: dict) -> dict:
    """A new nested dict: base updated by extra, key by key. Nothing of either is shared with the
    result, so writing into it cannot change them (overrides once leaked into sim.scenario's
    table this way)."""
    out = copy.deepcopy(base)
    for k, v in extra.items():
        out[k] = (
            deep_merge(out[k], v)
            if isinstance(v, dict) and isinstance(out.get(k), dict)
            else copy.deepcopy(v)
        )
    return out


def per_axis(value: float | tuple[float, ...], n: int) -> np.ndarray:
    """Broadcast a scalar-or-per-axis parameter to an (n,) array."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        raise ConfigError(f"per-axis parameter has {arr.size} values; expected 1 or {n}")
    return arr.copy()


class Impedance(Frozen):
    """Second-order reference impedance m x'' + c x' + k x = f (Eqs. 8-9), scalar or per axis.

    m [kg], c [N s/m], k [N/m]; all strictly positive so the model is stable (Sec. 3.1).
    """

    m: PerAxis = Field(description="virtual mass [kg]")
    c: PerAxis = Field(description="virtual damping [N s/m]")
    k: PerAxis = Field(description="virtual stiffness [N/m]")

    @model_validator(mode="after")
    def _same_length(self) -> Impedance:
        sizes = {len(v) for v in (self.m, self.c, self.k) if len(v) > 1}
        if len(sizes) > 1:
            raise ValueError(
                f"m, c and k given per axis must have the same length, got {sorted(sizes)}"
            )
        return self

    @classmethod
    def scalar(cls, m: float, c: float, k: float) -> Impedance:
        """The same (m, c, k) on every axis (configs may also give plain numbers)."""
        return cls(m=(m,), c=(c,), k=(k,))

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m, c, k) as (n,) arrays."""
        return per_axis(self.m, n), per_axis(self.c, n), per_axis(self.k, n)

    @property
    def omega_n(self) -> np.ndarray:
        """Natural frequency sqrt(k/m) [rad/s] per given axis."""
        n = _n_axes(self)
        m, _, k = self.arrays(n)
        return np.sqrt(k / m)

    @property
    def zeta(self) -> np.ndarray:
        """Damping ratio c / (2 sqrt(m k)) per given axis."""
        n = _n_axes(self)
        m, c, k = self.arrays(n)
        return c / (2.0 * np.sqrt(m * k))


def _n_axes(imp: Impedance) -> int:
    return max(len(v) for v in (imp.m, imp.c, imp.k))


class Scaling(Frozen):
    """Position scaling k_p (Eq. 8: x_imp_s - k_p x_m) and force scaling k_f (Eq. 9)."""

    k_p: float = Field(default=0.7, gt=0.0, le=10.0, description="position scaling [-]")
    k_f: float = Field(default=2.0, gt=0.0, le=100.0, description="force scaling [-]")


class HeartBand(Frozen):
    """The patient's heart-rate band [beats/min] the impedance models are tuned against (Sec. 3.3)."""

    hr_min_bpm: float = Field(default=60.0, gt=10.0, le=300.0)
    hr_max_bpm: float = Field(default=100.0, gt=10.0, le=300.0)
    schedule: bool = Field(
        default=False,
        description="re-design the impedances online when the band monitor warns (both stations, "
        "docs/heart.md, Scheduling); off: warn only",
    )

    @model_validator(mode="after")
    def _ordered(self) -> HeartBand:
        if self.hr_min_bpm > self.hr_max_bpm:
            raise ValueError(
                f"hr_min_bpm ({self.hr_min_bpm}) must not exceed hr_max_bpm ({self.hr_max_bpm})"
            )
        return self

    @property
    def omega_min(self) -> float:
        """Lowest heart frequency omega_HB,min [rad/s]."""
        return 2.0 * math.pi * self.hr_min_bpm / 60.0

    @property
    def omega_max(self) -> float:
        """Highest heart frequency omega_HB,max [rad/s]."""
        return 2.0 * math.pi * self.hr_max_bpm / 60.0


class Adaptation(Frozen):
    """Adaptation laws (22) for beta_hat and (24) for mu_hat, with optional robustness modifications.

    law = "pure": exactly (22) and (24) with H = diag(H).
    law = "robust": the same laws, normalised and bounded:
    - H is scaled per parameter by its physical size s_j^2 (s = body mass m_b for the mass,
      m_b * length_scale for the first moments, m_b * length_scale^2 for the inertias,
      friction_scale for the friction coefficients), i.e. the gradient law (22) in normalised
      parameters beta_j / s_j, so light links adapt as fast, relatively, as heavy ones;
    - a dead-zone: no adaptation while ||eps||_inf < dead_zone [m/s];
    - projection: beta_hat kept in the box beta_hat(0) +/- beta_rel * max(|beta_hat(0)|, s), and
      mu_hat in [0, mu_max]. A box projection with a diagonal H keeps V of Eq. (19)
      non-increasing whenever the true parameters lie in the box (beta_rel = 0.5 covers a +/-30 %
      initial error: truth in [0.77, 1.43] beta_hat(0)). The friction coefficients start at 0
      (the controllers have no friction guess), so their half-width is at least friction_box:
      beta_rel * friction_scale alone (0.01) excluded the slave plant's viscous 0.03 and Coulomb
      0.02 (tests/sim/test_truth_in_box.py checks every scenario's plant on both profiles).
    """

    law: Literal["pure", "robust"] = "robust"
    H: PerAxis = Field(
        default=(50.0,),
        description="adaptation gain matrix H (diagonal; scalar = same on all); with law = "
        "'robust' it multiplies the per-parameter scale s_j^2",
    )
    gamma: PositiveFloat = Field(
        default=2.0, description="robust-gain adaptation rate gamma [N s/m]"
    )
    mu0: PositiveFloat = Field(default=0.05, description="initial robust gain mu_hat(0) [N]")
    dead_zone: NonNegFloat = Field(default=2e-4, description="dead-zone on ||eps||_inf [m/s]")
    beta_rel: NonNegFloat = Field(default=0.5, description="projection box, relative half-width")
    length_scale: PositiveFloat = Field(default=0.05, description="body length scale [m]")
    friction_scale: PositiveFloat = Field(default=0.02, description="friction scale [N m (s/rad)]")
    friction_box: NonNegFloat = Field(
        default=0.05,
        description="least half-width of the projection box on the friction coefficients "
        "[N m (s/rad)]: holds the plants' viscous and Coulomb/break-away levels up to 0.04",
    )
    mu_max: PositiveFloat = Field(default=5.0, description="upper bound of mu_hat [N]")
    leakage: NonNegFloat = Field(
        default=0.0,
        le=100.0,
        description="sigma of the leakage on (24): mu_hat' = gamma ||eps||_1 - sigma (mu_hat - "
        "mu_hat(0)), applied also inside the dead-zone [1/s]; 0 = none (the paper's law)",
    )
    beta_leakage: NonNegFloat = Field(
        default=0.0,
        le=100.0,
        description="sigma_b of the leakage on (22): beta_hat' = -H Y^T J^-1 eps - sigma_b "
        "(beta_hat - beta_hat(0)), outside the dead-zone only [1/s]; 0 = none (the paper's law)",
    )


class Gains(Frozen):
    """BRAIC gains of Eqs. (10)-(16): eta_1 [1/s], eta_2 [1/s^2], eta_3 [1/s], tanh slope [s/m]."""

    eta1: PositiveFloat = Field(default=40.0, description="eta_1 of Eq. (10) [1/s]")
    eta2: PositiveFloat = Field(default=400.0, description="eta_2 of Eq. (10) [1/s^2]")
    eta3: PositiveFloat = Field(default=40.0, description="eta_3 of Eqs. (12)-(13) [1/s]")
    tanh_slope: PositiveFloat = Field(
        default=150.0, description="sgn(eps) replaced by tanh(slope eps) (paper: 150) [s/m]"
    )
    robust_gain_max: PositiveFloat | None = Field(
        default=None,
        description="cap on slope * mu_hat, the small-signal damping of the robust term [N s/m]; "
        "None = the paper's fixed slope",
    )
    adaptation: Adaptation = Adaptation()


class Side(Frozen):
    """One robot's reference impedance and its controller gains."""

    impedance: Impedance
    gains: Gains = Gains()


class TrocarCompensation(Frozen):
    """Trocar friction identified online and taken out of the sensed force (Sec. 6.5.2,
        common.trocar): f_env - f_fric in Eqs. (8) and (9). The static model along the approach axis
        f_fric(v) = [F_c + (F_s - F_c) exp(-(|v|/v_s)^delta)] tanh(v / v_eps) + b v, with v_s and delta
        given, F_c, F_s - F_c and b identified by recursive least squares in free motion (until the
    first contact the whole axial force is taken as friction)."""

    enabled: bool = Field(default=False, description="use f_env - f_fric in Eqs. (8), (9)")
    stribeck_velocity: PositiveFloat = Field(default=0.01, le=1.0, description="v_s [m/s]")
    exponent: PositiveFloat = Field(default=2.0, le=10.0, description="delta [-]")
    bristle_stiffness: PositiveFloat = Field(
        default=2e4, le=1e6, description="sigma0 of the LuGre observer, not identified [N/m]"
    )
    bristle_damping: NonNegFloat = Field(
        default=50.0,
        le=1e3,
        description="sigma1 of the observer, not identified [N s/m] (0 chatters: common.trocar)",
    )
    cutoff_hz: PositiveFloat = Field(
        default=20.0, le=500.0, description="low-pass on v and f for the identification [Hz]"
    )
    v_min: PositiveFloat = Field(
        default=0.005, le=0.5, description="identify only while |v| (low-passed) exceeds this [m/s]"
    )
    p0: PositiveFloat = Field(default=100.0, description="initial RLS covariance (per parameter)")
    forgetting: float = Field(default=1.0, gt=0.9, le=1.0, description="RLS forgetting factor")
    contact_residual_n: PositiveFloat = Field(
        default=0.3, description="|f - f_fric| above this means contact [N]"
    )
    contact_s: PositiveFloat = Field(
        default=0.02, description="... for this long: identification stops [s]"
    )
    warmup_s: PositiveFloat = Field(
        default=0.5, description="identified motion before the model's bounds are trusted [s]"
    )
    prior_max_n: PositiveFloat = Field(
        default=3.0, description="largest trocar friction expected, before warm-up [N]"
    )


class Bilateral(Frozen):
    """Both impedance models, the scaling and the heart band they are tuned for."""

    name: str = "custom"
    description: str = ""
    master: Side
    slave: Side
    scaling: Scaling = Scaling()
    heart_band: HeartBand = HeartBand()
    trocar_compensation: TrocarCompensation = TrocarCompensation()


# ---------------------------------------------------------------------------------------------
# Presets. Impedances are the paper's; gains are ours (docs/gains.md).
# ---------------------------------------------------------------------------------------------
# The lab plant's driver (velocity filter, one period of actuation delay) sets the gains
# (docs/gains.md, "Margins"): robust_gain_max keeps the whole BRAIC loop near eps = 0 at a
# phase margin of about 47 deg on the nominal lab plant and above 20 deg with both velocity
# cut-offs halved and two periods of delay (common.loop_limits.braic_margins; master 5 N s/m
# on its 13 g (model) / 22 g (lab) handle, slave 20 N s/m on its 0.12 / 0.16 kg tip). The
# dead-zones sit 3-4x above the per-axis encoder noise of eps (master 7.7 mm/s, slave 2 mm/s
# RMS), and the leakage bounds mu_hat where noise or a limit cycle keeps eps above them; the
# leakage on (22) stops beta_hat's drift under the plant's unmodelled friction and kinematics.
MASTER_GAINS = Gains(
    eta1=30.0,
    eta2=225.0,
    eta3=30.0,
    robust_gain_max=5.0,
    adaptation=Adaptation(dead_zone=0.025, leakage=0.1, beta_leakage=0.3),
)
SLAVE_GAINS = Gains(
    eta1=60.0,
    eta2=900.0,
    eta3=60.0,
    robust_gain_max=20.0,
    adaptation=Adaptation(gamma=10.0, dead_zone=0.008, leakage=0.1, beta_leakage=0.2),
)

_TABLE1_MASTER = Impedance.scalar(16.0, 11.2, 4.0)
_TABLE1_SLAVE = Impedance.scalar(0.04, 2.8, 100.0)

PRESETS: dict[str, Bilateral] = {
    "table1": Bilateral(
        name="table1",
        description="Table 1, Sec. 6.1: normal heart rate 60-100 bpm",
        master=Side(impedance=_TABLE1_MASTER, gains=MASTER_GAINS),
        slave=Side(impedance=_TABLE1_SLAVE, gains=SLAVE_GAINS),
        heart_band=HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0),
    ),
    "table2": Bilateral(
        name="table2",
        description="Table 2, Sec. 6.4: high heart rate 100-180 bpm (c_s as printed: zeta_s = 0.22)",
        master=Side(impedance=Impedance.scalar(4.0, 5.6, 4.0), gains=MASTER_GAINS),
        slave=Side(impedance=Impedance.scalar(0.011, 0.467, 100.0), gains=SLAVE_GAINS),
        heart_band=HeartBand(hr_min_bpm=100.0, hr_max_bpm=180.0),
    ),
    "slave-sluggish": Bilateral(
        name="slave-sluggish",
        description="Sec. 6.2 first case: slave omega_n = 2 rad/s (m_s = 25, c_s = 70, k_s = 100)",
        master=Side(impedance=_TABLE1_MASTER, gains=MASTER_GAINS),
        slave=Side(impedance=Impedance.scalar(25.0, 70.0, 100.0), gains=SLAVE_GAINS),
        heart_band=HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0),
    ),
    "master-soft": Bilateral(
        name="master-soft",
        description="Sec. 6.2 second case: soft master k_m = 1 (m_m = 4, c_m = 2.8)",
        master=Side(impedance=Impedance.scalar(4.0, 2.8, 1.0), gains=MASTER_GAINS),
        slave=Side(impedance=_TABLE1_SLAVE, gains=SLAVE_GAINS),
        heart_band=HeartBand(hr_min_bpm=60.0, hr_max_bpm=100.0),
    ),
}


def preset(name: str) -> Bilateral:
    """The named preset; ConfigError listing the valid names otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown preset {name!r}; valid presets: {', '.join(sorted(PRESETS))}"
        ) from None


def describe_validation_error(err: ValidationError) -> str:
    """One line naming the first offending field and what is accepted (for CLI messages)."""
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"]) or "<root>"
    ctx = e.get("ctx") or {}
    bounds = ", ".join(f"{k} {v}" for k, v in ctx.items() if k in ("gt", "ge", "lt", "le"))
    accepted = f" (accepted: {bounds})" if bounds else ""
    msg = str(e["msg"]).removeprefix("Value error, ")
    if not e["loc"] or isinstance(e.get("input"), dict):
        return f"{loc}: {msg}{accepted}"
    return f"{loc}: {msg}{accepted}; got {e.get('input')!r}"
