"""The trocar comparison's figures (issue 16 part 4; docs/trocar.md): bounds of a lockstep
run from the plant's true forces, since with the wrist sensor the sensed f_env holds the
friction, and the three cases scripts/trocar_compare.py and tests/sim/test_trocar_bounds.py run.
"""

from __future__ import annotations

import numpy as np

from console.station import LAYOUT as CL
from sim.lockstep import TRUTH_FIELDS, RunResult, run
from sim.metrics import hf_part, rms
from sim.scenario import load_config
from slave_station.station import LAYOUT as SL

CHATTER_CUT_HZ = 80.0  # above the heart's harmonics, below the chatter in the port (~150 Hz)
CASES = {
    "no trocar": ["trocar.enabled=false"],
    "trocar, uncompensated": [],
    "trocar, compensated": ["trocar_compensation.enabled=true"],
}


def run_cases(seed: int = 0, extra: tuple[str, ...] = ()) -> dict[str, tuple[dict, RunResult]]:
    """{case: (trocar_report, RunResult)} of the `trocar` scenario for each of CASES."""
    out = {}
    for name, sets in CASES.items():
        cfg = load_config("trocar", [f"seed={seed}", *sets, *extra])
        last: dict = {}
        result = run(cfg, observe=lambda _i, _c, s, last=last: last.update(state=s.trocar_state))
        out[name] = (trocar_report(result, last.get("state")), result)
    return out


def trocar_report(result: RunResult, trocar_state=None) -> dict[str, object]:  # type: ignore[no-untyped-def]
    """A lockstep run's bounds from the plant's true forces (tissue contact, f_sur).

    felt_error_n: RMS over the hold of the slow part (below half the heart rate, sim.metrics'
    hf cut) of f_sur - k_f f_tissue, both true: the error in the force the surgeon feels, which
    holds what Eq. (9) renders besides k_f f_env (its spring k_m x_imp_m, mass and damper).
    felt_error_eq9_n: the same of f_sur - k_f f_tissue - (m_m x'' + c_m x' + k_m x) of x_imp_m,
    the felt force's error against Eq. (9) driven by the true tissue force.
    model_force_error_n: RMS over the hold of (f_env the impedance models got - f_tissue) along x.
    slave_velocity_hf_rms_mm_s: RMS over the hold of the part at or above 80 Hz of the slave's
    sensed velocity along x: the chatter in the port (~150 Hz) shows there.
    With ``trocar_state`` (common.trocar.TrocarState): the identified F_c, F_s, b and their
    relative errors against the plant's.
    """
    cfg, m = result.config, result.metrics()
    tissue = result.truth[:, TRUTH_FIELDS.index("contact_fx")]
    t = SL.get(result.slave, "t")[:, 0]
    out: dict[str, object] = {
        k: m[k]
        for k in (
            "tracking_error_master_max_mm",
            "tracking_error_slave_max_mm",
            "hf_attenuation_true_db",
        )
    }
    out["f_env_peak_true_n"] = float(tissue.max())
    hw = result.hold_window
    if hw is not None:
        h = (t >= hw[0]) & (t < hw[1])
        f_cut = 0.5 * cfg.heart.rate_bpm / 60.0
        felt = result.f_sur_true[h, 0] - cfg.scaling.k_f * tissue[h]
        out["contact_loss_true"] = float(np.mean(tissue[h] < 0.05))
        out["felt_error_n"] = rms(felt - hf_part(felt, cfg.dt, f_cut))
        tc = CL.get(result.console, "t")[:, 0]
        hc = (tc >= hw[0]) & (tc < hw[1])
        x = CL.get(result.console, "x_imp_m")[:, 0]
        xd = np.gradient(x, cfg.dt)
        xdd = np.gradient(xd, cfg.dt)
        m, c, k = (float(a[0]) for a in cfg.master.impedance.arrays(3))
        rendered = (m * xdd + c * xd + k * x)[hc]
        eq9 = result.f_sur_true[hc, 0] - cfg.scaling.k_f * tissue[h] - rendered
        out["felt_error_eq9_n"] = rms(eq9 - hf_part(eq9, cfg.dt, f_cut))
        out["model_force_error_n"] = rms(SL.get(result.slave, "f_env")[h, 0] - tissue[h])
        v = SL.get(result.slave, "v_s")[h, 0]
        out["slave_velocity_hf_rms_mm_s"] = 1e3 * rms(hf_part(v, cfg.dt, CHATTER_CUT_HZ))
    if trocar_state is not None:
        tr = cfg.trocar
        est = trocar_state.theta
        plant = (tr.coulomb_n, tr.static_n, tr.viscous)
        got = (float(est[0]), float(est[0] + est[1]), float(est[2]))
        out["identified"] = dict(zip(("F_c", "F_s", "b"), got, strict=True))
        out["identified_rel_error"] = {
            k: abs(g - p) / p for k, g, p in zip(("F_c", "F_s", "b"), got, plant, strict=True)
        }
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}
