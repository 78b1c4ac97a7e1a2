"""Run the five scenarios of Sec. 6 on both plant profiles and print the README's results table
(markdown): each cell gives the ideal and the lab figure side by side.

With ``--figures DIR`` it also writes the README's figures there (from the runs on the default
profile, lab):
``SCENARIO_NAME.png`` for the FIGURES below, as `bht experiment` draws them.

.venv/bin/python scripts/paper_results.py [--figures docs/figures] [--profiles ideal,lab]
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

DEFAULT_PROFILE = "lab"  # sim.lab.PlantProfile's default: the README's figures are of it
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
    ap.add_argument(
        "--profiles", default="ideal,lab", help="plant profiles, comma-separated (ideal,lab)"
    )
    args = ap.parse_args(argv)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    rows: dict[str, dict[str, dict]] = {name: {} for name in SCENARIOS}
    for profile in profiles:
        for name in SCENARIOS:
            r = run(load_config(name, [f"plant.profile={profile}"]))
            if args.figures is not None and name in FIGURES and profile == DEFAULT_PROFILE:
                _copy_figures(name, r, args.figures)
            m = r.metrics(realtime_factor=r.realtime_factor)
            rows[name][profile] = m
            rtf = m["realtime_factor"]
            print(f"{name} ({profile}): done ({rtf:.1f}x real time)", file=sys.stderr)
    print(table(rows, profiles))
    return 0


def _f(v, fmt: str) -> str:
    return "n/a" if v is None else format(v, fmt)


def table(rows: dict[str, dict[str, dict]], profiles: list[str]) -> str:
    """The README's results table: per scenario one row per plant profile, next to each other."""
    out = [
        "| scenario | plant | max tracking error master / slave [mm] (whole run) "
        "| f_env peak [N] | contact loss in hold / from touch "
        "| heartbeat attenuation at the hand, sensed / true forces [dB] |",
        "|---|---|---|---|---|---|",
    ]
    for name in SCENARIOS:
        for p in profiles:
            m, t1 = rows[name][p], rows["table1"][p]
            track = (
                f"{_f(m['tracking_error_master_max_mm'], '.2f')} / "
                f"{_f(m['tracking_error_slave_max_mm'], '.2f')} "
                f"({_f(m['tracking_error_master_max_all_mm'], '.2f')} / "
                f"{_f(m['tracking_error_slave_max_all_mm'], '.2f')})"
            )
            peak = _f(m["f_env_peak_n"], ".2f")
            if name == "slave-sluggish":
                peak += f" ({m['f_env_peak_n'] / t1['f_env_peak_n']:.1f}x table1)"
            loss = (
                f"{_f(m['contact_loss_fraction'], '.2f')} / "
                f"{_f(m['contact_loss_fraction_from_touch'], '.2f')}"
            )
            att = f"{_f(m['hf_attenuation_db'], '.1f')} / {_f(m['hf_attenuation_true_db'], '.1f')}"
            if name in ("master-soft", "dfr"):
                att += f" ({t1['hf_attenuation_db'] - m['hf_attenuation_db']:.1f} dB worse)"
            label = f"{name} ({m['heart_rate_bpm']:g} bpm)" if p == profiles[0] else ""
            out.append(f"| {label} | {p} | {track} | {peak} | {loss} | {att} |")
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
