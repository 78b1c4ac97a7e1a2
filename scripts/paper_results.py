"""Run the five scenarios of Sec. 6 and print the README's results table (markdown).

.venv/bin/python scripts/paper_results.py
"""

from __future__ import annotations

import sys

from sim.lockstep import run
from sim.metrics import compute_metrics
from sim.scenario import load_config


def main() -> int:
    rows = []
    for name in ("table1", "table2", "slave-sluggish", "master-soft", "dfr"):
        cfg = load_config(name)
        r = run(cfg)
        m = compute_metrics(
            name,
            cfg.heart.rate_bpm,
            cfg.scaling.k_f,
            r.console,
            r.slave,
            r.hold_window,
            r.realtime_factor,
            cfg.dt,
        )
        rows.append(m)
        print(f"{name}: done ({m['realtime_factor']:.1f}x real time)", file=sys.stderr)
    t1 = rows[0]

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    print(
        "| scenario | max tracking error master / slave [mm] | f_env peak [N] | contact loss "
        "| heartbeat attenuation at the hand [dB] |"
    )
    print("|---|---|---|---|---|")
    for m in rows:
        note = ""
        if m["scenario"] == "slave-sluggish":
            note = f" ({m['f_env_peak_n'] / t1['f_env_peak_n']:.1f} x table1)"
        att = f(m["hf_attenuation_db"], ".1f")
        if m["scenario"] in ("master-soft", "dfr"):
            att += f" ({t1['hf_attenuation_db'] - m['hf_attenuation_db']:.1f} dB worse)"
        print(
            f"| {m['scenario']} ({m['heart_rate_bpm']:g} bpm) | "
            f"{f(m['tracking_error_master_max_mm'], '.2f')} / "
            f"{f(m['tracking_error_slave_max_mm'], '.2f')} | {m['f_env_peak_n']:.2f}{note} | "
            f"{m['contact_loss_fraction']:.2f} | {att} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
