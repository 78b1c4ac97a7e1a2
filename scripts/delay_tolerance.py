"""The delay-tolerance study of docs/delay.md: one `bht sweep` per scenario, then a markdown
table of where each bound first fails, with and without the passivity layer, and one figure.

    python scripts/delay_tolerance.py --out out/delay            # runs (resumable) and reports
    python scripts/delay_tolerance.py --out out/delay --report   # only the report of what ran
    ... --figure docs/figures/delay.png                          # and the combined figure

Each run: 5 ms jitter, 1 % independent loss, seed 0, the scenario's 40 s unless --duration.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

DELAYS = (5, 50, 100, 200, 300, 400, 500)  # [ms] one way (5: the smallest with 5 ms jitter)
SCENARIOS = ("table1", "table2")
# metric, bound, True when the bound is a maximum
BOUNDS = (
    ("tracking_error_slave_max_mm", 2.0, True),
    ("tracking_error_master_max_mm", 2.0, True),
    ("hf_attenuation_db", 10.0, False),
    ("contact_loss_fraction", 0.02, True),
    ("f_env_peak_n", 3.0, True),
)
PLOT = ("tracking_error_slave_max_mm", "hf_attenuation_db", "contact_loss_fraction",
        "f_env_peak_n", "tdpa_drift_max_mm")  # fmt: skip


def sweep_argv(name: str, out: Path, duration: float | None, jobs: int) -> list[str]:
    argv = [sys.executable, "-m", "bht.cli", "sweep", name, "--out", str(out / name),
            "--grid", "link.delay_ms=" + ",".join(map(str, DELAYS)),
            "--grid", "teleop.passivity=none,tdpa", "--set", "link.jitter_ms=5",
            "--set", "link.loss=0.01", "--jobs", str(jobs), "--plot", ",".join(PLOT)]  # fmt: skip
    return argv + (["--set", f"duration_s={duration:g}"] if duration else [])


def fails(value, bound: float, is_max: bool) -> bool:
    if value is None:
        return True  # no hold window / no contact: the bound cannot be shown
    return value > bound if is_max else value < bound


def report(out: Path) -> str:
    lines = []
    for name in SCENARIOS:
        rows = json.loads((out / name / "table.json").read_text())
        lines += [f"### {name}", "",
                  "| passivity | delay ms | " + " | ".join(m for m, _, _ in BOUNDS)
                  + " | drift max / final mm | W min J |", "|---" * (len(BOUNDS) + 4) + "|"]  # fmt: skip
        for pas in ("none", "tdpa"):
            sel = sorted((r for r in rows if r["teleop.passivity"] == pas),
                         key=lambda r: float(r["link.delay_ms"]))  # fmt: skip
            for r in sel:
                cells = []
                for m, b, mx in BOUNDS:
                    v = r.get(m)
                    s = "n/a" if v is None else f"{v:.3g}"
                    cells.append(f"**{s}**" if fails(v, b, mx) else s)
                lines.append(f"| {pas} | {r['link.delay_ms']} | " + " | ".join(cells)
                             + f" | {r.get('tdpa_drift_max_mm') or 0:.2f} / "
                             f"{r.get('tdpa_drift_final_mm') or 0:.2f} | "
                             f"{r.get('tdpa_w_min_j') or 0:.2g} |")  # fmt: skip
            first = []
            for m, b, mx in BOUNDS:
                bad = [float(r["link.delay_ms"]) for r in sel if fails(r.get(m), b, mx)]
                first.append(f"{m}: {min(bad):g} ms" if bad else f"{m}: held to 500 ms")
            lines.append("")
            lines.append(f"{pas}: first failure — " + "; ".join(first))
            lines.append("")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--duration", type=float, default=None, help="simulated s (default: 40)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report", action="store_true", help="only report what has run")
    p.add_argument("--figure", type=Path, default=None, help="write the combined figure here")
    a = p.parse_args()
    if not a.report:
        for name in SCENARIOS:
            subprocess.run(sweep_argv(name, a.out, a.duration, a.jobs), check=True)
    print(report(a.out))
    if a.figure is not None:
        figure(a.out, a.figure)
    return 0


def figure(out: Path, path: Path) -> None:
    """The bound metrics against the delay: both scenarios, with and without the layer."""
    from bht.sweep import BOUNDS as LINES
    from bht.sweep import write_figure

    rows = [r for n in SCENARIOS for r in json.loads((out / n / "table.json").read_text())]
    grid = [("link.delay_ms", []), ("scenario", []), ("teleop.passivity", [])]
    write_figure(rows, grid, list(PLOT), path, LINES)


if __name__ == "__main__":
    sys.exit(main())
