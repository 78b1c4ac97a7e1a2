"""PNG figures mirroring the paper's Figs. 5-8 (positions, forces, sliding surfaces, robust gains)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from console.station import LAYOUT as CL
from slave_station.station import LAYOUT as SL


def _plt():
    # matplotlib is slow to import: only a run that writes figures loads it, with the Agg
    # backend chosen before pyplot is imported (no display needed)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax, hold):
    if hold is not None:
        ax.axvspan(hold[0], hold[1], color="0.9", zorder=0, label="hold window")


def write_figures(
    out: Path, title: str, console: np.ndarray, slave: np.ndarray, registration: np.ndarray, hold
) -> list[Path]:
    """positions.png (Fig. 5), forces.png (Fig. 6), sliding_surfaces.png (Fig. 7), robust_gains.png (Fig. 8)."""
    plt = _plt()
    tc, ts = CL.get(console, "t")[:, 0], SL.get(slave, "t")[:, 0]
    paths = []

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for j, (ax, axis) in enumerate(zip(axes, "xy", strict=True)):
        _shade(ax, hold)
        ax.plot(tc, 1e3 * CL.get(console, "x_m")[:, j], label="master x_m")
        ax.plot(
            tc, 1e3 * CL.get(console, "x_imp_m")[:, j], "--", label="master impedance x_imp_m (9)"
        )
        ax.plot(ts, 1e3 * (SL.get(slave, "x_s")[:, j] - registration[j]), label="slave x_s")
        ax.plot(
            ts,
            1e3 * (SL.get(slave, "x_imp_s")[:, j] - registration[j]),
            ":",
            label="slave impedance x_imp_s (8)",
        )
        ax.plot(
            ts,
            1e3 * (SL.get(slave, "kp_x_m")[:, j] - registration[j]),
            lw=0.8,
            alpha=0.7,
            label="k_p x_m",
        )
        ax.set_ylabel(f"{axis} position [mm]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3, loc="lower right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: positions (cf. Figs. 5, 9a-12a); slave relative to its registration")
    paths.append(_save(fig, out / "positions.png"))

    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for j, (ax, axis) in enumerate(zip(axes, "xy", strict=True)):
        _shade(ax, hold)
        ax.plot(tc, CL.get(console, "kf_f_env")[:, j], label="k_f f_env (at the console)")
        ax.plot(tc, CL.get(console, "f_sur")[:, j], label="f_sur (surgeon)")
        ax.set_ylabel(f"{axis} force [N]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: scaled heart force and surgeon force (cf. Figs. 6, 9b-12b)")
    paths.append(_save(fig, out / "forces.png"))

    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    for ax, tab, lay, name, t in (
        (axes[0], console, CL, "eps_m", tc),
        (axes[1], slave, SL, "eps_s", ts),
    ):
        e = lay.get(tab, name)
        for j in range(e.shape[1]):
            ax.plot(t, e[:, j], lw=0.8, label=f"{name}[{'xyz'[j]}]")
        ax.set_ylabel(f"{name} [m/s]")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: sliding surfaces (10) (cf. Fig. 7)")
    paths.append(_save(fig, out / "sliding_surfaces.png"))

    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(tc, CL.get(console, "mu_m")[:, 0], label="mu_hat_m")
    ax.plot(ts, SL.get(slave, "mu_s")[:, 0], label="mu_hat_s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("robust gain [N]")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.suptitle(f"{title}: robust gains, adaptation law (24) (cf. Fig. 8)")
    paths.append(_save(fig, out / "robust_gains.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path
