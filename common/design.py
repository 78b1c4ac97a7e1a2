"""Impedance design and assessment against a heart-rate band (Sec. 3.2-3.3).

Forward: (stiffness, damping ratio, natural frequency) -> (m, c, k), and from a heart-rate band
omega_ns = separation * omega_HB,max (slave, Sec. 3.2) and omega_nm = omega_HB,min / separation
(master, Sec. 3.3) with zeta = 0.7 and separation 10 ("e.g., ten times").

Reverse: for given (m, c, k) and a band, report omega_n, zeta and each rule with its detail.

How the slave rule is checked. Sec. 3.2 asks for omega_ns >> omega_HB so that the deviation x~_imp_s
has "its maximum magnitude, about F_env / k_s" and "nearly the same phase" as the heart force (no
phase distortion). The paper's own validated designs sit at omega_ns / omega_HB,max = 4.8 (Table 1,
50 rad/s for 100 bpm) and 5.1 (Table 2, 95 rad/s for 180 bpm), below the literal 10x guideline. We
therefore check what Sec. 3.2 requires -- the phase lag and gain of Eq. (8) at omega_HB,max -- with
limits (20 deg, +/-1 dB) that the paper's tables meet (17 deg and 16 deg at zeta = 0.7), and report
the ratio to the 10x guideline in the rule's detail. The designer uses the 10x guideline itself
(8 deg of lag), so a designed model always passes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from pydantic import Field

from common.config import Bilateral, Frozen, HeartBand, Impedance, Scaling, Side

ZETA_DESIGN = 0.7  # Sec. 3.2-3.3


class Criteria(Frozen):
    """Limits used by the assessment (all documented in docs/tuning.md)."""

    separation: float = Field(default=10.0, gt=1.0, description="Sec. 3.2-3.3 guideline factor")
    zeta_target: float = Field(default=ZETA_DESIGN, gt=0.0)
    zeta_tol: float = Field(default=0.05, gt=0.0)
    max_phase_lag_deg: float = Field(default=20.0, gt=0.0, lt=90.0)
    max_gain_error_db: float = Field(default=1.0, gt=0.0)
    tissue_k: float = Field(default=300.0, gt=0.0, description="expected tissue stiffness [N/m]")
    target_force_n: float = Field(default=1.0, gt=0.0, description="intended contact force [N]")
    max_static_deviation_m: float = Field(default=0.02, gt=0.0, description="slave too soft [m]")
    min_absorbed_fraction: float = Field(default=0.5, gt=0.0, lt=1.0, description="slave too stiff")
    hf_force_n: float = Field(default=1.0, gt=0.0, description="heart force amplitude [N]")
    max_hf_m_per_n: float = Field(default=0.01, gt=0.0, description="master too soft [m/N]")
    hand_offset_m: float = Field(default=0.02, gt=0.0, description="hand offset from home [m]")
    max_reflection_error: float = Field(default=0.1, gt=0.0, description="master too stiff [-]")


@dataclass(frozen=True)
class Rule:
    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class Assessment:
    m: float
    c: float
    k: float
    omega_n: float
    zeta: float
    rules: list[Rule] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.rules)

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["rules"] = [asdict(r) for r in self.rules]
        return d


def impedance_from(k: float, zeta: float, omega_n: float) -> Impedance:
    """(m, c, k) from stiffness k [N/m], damping ratio zeta and omega_n [rad/s]: m = k/w^2, c = 2 zeta sqrt(mk)."""
    m = k / omega_n**2
    return Impedance.scalar(m, 2.0 * zeta * math.sqrt(m * k), k)


def design(
    band: HeartBand,
    k_s: float,
    k_m: float,
    zeta: float = ZETA_DESIGN,
    separation: float = 10.0,
    scaling: Scaling | None = None,
) -> Bilateral:
    """Both models for a heart band: omega_ns = sep * omega_HB,max, omega_nm = omega_HB,min / sep."""
    slave = impedance_from(k_s, zeta, separation * band.omega_max)
    master = impedance_from(k_m, zeta, band.omega_min / separation)
    return Bilateral(
        name="designed",
        description=f"designed for {band.hr_min_bpm:g}-{band.hr_max_bpm:g} bpm",
        master=Side(impedance=master),
        slave=Side(impedance=slave),
        scaling=scaling or Scaling(),
        heart_band=band,
    )


def _scalar(imp: Impedance) -> tuple[float, float, float]:
    """First axis of an impedance (the in-plane axes of the paper's scalar tables)."""
    return float(imp.m[0]), float(imp.c[0]), float(imp.k[0])


def _response(m: float, c: float, k: float, w: float) -> complex:
    return 1.0 / complex(k - m * w * w, c * w)


def _damping_rule(name: str, zeta: float, cr: Criteria) -> Rule:
    ok = abs(zeta - cr.zeta_target) <= cr.zeta_tol
    return Rule(name, ok, f"zeta = {zeta:.3f} (target {cr.zeta_target} +/- {cr.zeta_tol})")


def assess_slave(imp: Impedance, band: HeartBand, cr: Criteria | None = None) -> Assessment:
    """Rules of Sec. 3.2 for the slave model (8)."""
    cr = cr or Criteria()
    m, c, k = _scalar(imp)
    wn, zeta = math.sqrt(k / m), c / (2.0 * math.sqrt(m * k))
    g = _response(m, c, k, band.omega_max) * k  # normalised to the static compliance 1/k
    lag = -math.degrees(math.atan2(g.imag, g.real))
    gain_db = 20.0 * math.log10(abs(g))
    ratio = wn / band.omega_max
    bw_ok = lag <= cr.max_phase_lag_deg and abs(gain_db) <= cr.max_gain_error_db
    guideline = "meets" if ratio >= cr.separation else "below"
    deviation = cr.target_force_n / k
    absorbed = cr.tissue_k / (k + cr.tissue_k)
    rules = [
        _damping_rule("slave_damping", zeta, cr),
        Rule(
            "slave_bandwidth",
            bw_ok,
            f"omega_ns = {wn:.2f} rad/s = {ratio:.1f} x omega_HB,max ({guideline} the "
            f"{cr.separation:g}x guideline); at {band.hr_max_bpm:g} bpm phase lag {lag:.1f} deg "
            f"(limit {cr.max_phase_lag_deg:g}), gain {gain_db:+.2f} dB (limit +/-{cr.max_gain_error_db:g})"
            + ("" if bw_ok else "; too sluggish: the slave cannot comply with the heartbeat"),
        ),
        Rule(
            "slave_stiffness",
            deviation <= cr.max_static_deviation_m and absorbed >= cr.min_absorbed_fraction,
            f"static deviation {1e3 * deviation:.1f} mm at {cr.target_force_n:g} N (too soft above "
            f"{1e3 * cr.max_static_deviation_m:g} mm); absorbs {100 * absorbed:.0f} % of the heart "
            f"motion on {cr.tissue_k:g} N/m tissue (too stiff below {100 * cr.min_absorbed_fraction:.0f} %)",
        ),
    ]
    return Assessment(m, c, k, wn, zeta, rules)


def assess_master(
    imp: Impedance, band: HeartBand, k_f: float, cr: Criteria | None = None
) -> Assessment:
    """Rules of Sec. 3.3 for the master model (9)."""
    cr = cr or Criteria()
    m, c, k = _scalar(imp)
    wn, zeta = math.sqrt(k / m), c / (2.0 * math.sqrt(m * k))
    limit = band.omega_min / cr.separation
    g = abs(_response(m, c, k, band.omega_min))
    atten_db = 20.0 * math.log10(g * k)
    hf = k_f * g  # |x_imp_m| per newton of heart force at omega_HB,min [m/N]
    refl = k * cr.hand_offset_m / (k_f * cr.target_force_n)
    rules = [
        _damping_rule("master_damping", zeta, cr),
        Rule(
            "master_filtering",
            wn <= limit * (1.0 + 1e-9),
            f"omega_nm = {wn:.3f} rad/s (needs <= omega_HB,min / {cr.separation:g} = {limit:.3f}); "
            f"k_f f_env reaches x_imp_m at {atten_db:.1f} dB of its static gain at {band.hr_min_bpm:g} bpm",
        ),
        Rule(
            "master_hf_response",
            hf <= cr.max_hf_m_per_n,
            f"x_imp_m oscillates {1e3 * hf * cr.hf_force_n:.1f} mm per {cr.hf_force_n:g} N of heart "
            f"force at {band.hr_min_bpm:g} bpm (limit {1e3 * cr.max_hf_m_per_n * cr.hf_force_n:g} mm; "
            f"static k_f F / k_m = {1e3 * k_f * cr.hf_force_n / k:.0f} mm)"
            + (
                "" if hf <= cr.max_hf_m_per_n else "; k_m too small: the heartbeat reaches the hand"
            ),
        ),
        Rule(
            "master_force_reflection",
            refl <= cr.max_reflection_error,
            f"k_m x_imp_m = {k * cr.hand_offset_m:.3f} N at {1e3 * cr.hand_offset_m:g} mm from home, "
            f"{100 * refl:.0f} % of the felt k_f x {cr.target_force_n:g} N (too stiff above "
            f"{100 * cr.max_reflection_error:.0f} %)",
        ),
    ]
    return Assessment(m, c, k, wn, zeta, rules)


def assess(
    cfg: Bilateral, band: HeartBand | None = None, cr: Criteria | None = None
) -> dict[str, Assessment]:
    """Both sides against a band (default: the config's own)."""
    band = band or cfg.heart_band
    return {
        "master": assess_master(cfg.master.impedance, band, cfg.scaling.k_f, cr),
        "slave": assess_slave(cfg.slave.impedance, band, cr),
    }


def bode(cfg: Bilateral, omega: np.ndarray) -> dict[str, np.ndarray]:
    """Frequency responses of Figs. 2-3: slave x~/f_env = -G_s, master x_imp_m/f_env = -k_f G_m [m/N]."""
    ms, cs, ks = _scalar(cfg.slave.impedance)
    mm, cm, km = _scalar(cfg.master.impedance)
    gs = -1.0 / (ks - ms * omega**2 + 1j * cs * omega)
    gm = -cfg.scaling.k_f / (km - mm * omega**2 + 1j * cm * omega)
    return {"omega": omega, "slave": gs, "master": gm}
