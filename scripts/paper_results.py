"""Run the five scenarios of Sec. 6 and print the README's results table (markdown).

With ``--figures DIR`` it also writes the README's figures there: ``SCENARIO_NAME.png`` for the
FIGURES below, as `bht experiment` draws them.

.venv/bin/python scripts/paper_results.py [--figures docs/figures]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from bht.figures import write_figures
from sim.lockstep import run
from sim.scenario import load_config

SCENARIOS = ("table1", "table2", "slave-sluggish", "master-soft", "dfr")
FIGURES = {"table1": ("positions", "forces", "sliding_surfaces"), "dfr": ("forces",)}


def _copy_figures(name: str, r, out: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        write_figures(Path(tmp), name, r.console, r.slave, r.registration, r.hold_window)
        for fig in FIGURES[name]:
            shutil.copyfile(Path(tmp) / f"{fig}.png", out / f"{name}_{fig}.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", type=Path, help="also write the README's figures to this folder")
    args = ap.parse_args(argv)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in SCENARIOS:
        cfg = load_config(name)
        r = run(cfg)
        if args.figures is not None and name in FIGURES:
            _copy_figures(name, r, args.figures)
        m = r.metrics(realtime_factor=r.realtime_factor)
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
