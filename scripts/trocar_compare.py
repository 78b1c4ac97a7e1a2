"""Trocar friction with and without compensation (issue 16 part 4; docs/trocar.md).

Runs the `trocar` scenario on the lab plant three ways: no trocar, the trocar uncompensated
(f_env with the friction in Eqs. (8), (9)), and compensated (f_env - f_fric, common.trocar), and
prints each run's bounds from the plant's true forces (sim.trocar_metrics.trocar_report) and, for the
compensated run, the identified friction against the plant's. Optionally draws the figure.

    .venv/bin/python scripts/trocar_compare.py [--seed 0] [--figure docs/figures/trocar.png]
"""

from __future__ import annotations

import argparse
import json

from sim.trocar_metrics import run_cases


def figure(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from console.station import LAYOUT as CL
    from sim.lockstep import TRUTH_FIELDS
    from slave_station.station import LAYOUT as SL

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, (name, (_, r)) in zip(axes, results.items(), strict=True):
        t = SL.get(r.slave, "t")[:, 0]
        kf = r.config.scaling.k_f
        tissue = r.truth[:, TRUTH_FIELDS.index("contact_fx")]
        ax.plot(t, kf * tissue, lw=0.6, label="k_f f_env (true tissue force)")
        ax.plot(t, r.f_sur_true[:, 0], lw=0.8, label="f_sur (true)")
        ax.plot(t, SL.get(r.slave, "f_fric")[:, 0], lw=0.6, label="f_fric subtracted")
        if r.hold_window:
            ax.axvspan(*r.hold_window, color="0.9", zorder=0)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("N")
        ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    del CL


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", default=None, help="PNG path for the forces figure")
    args = ap.parse_args()
    results = run_cases(args.seed)
    for name, (rep, _) in results.items():
        print(name, json.dumps(rep))
    if args.figure:
        figure(results, args.figure)


if __name__ == "__main__":
    main()
