"""Band scheduling on `ramp` (issue 16 part 3): table1's fixed tuning against heart_band.schedule
(docs/heart.md, Scheduling). Prints each run's metrics that the bounds are about, the switches
(time, band) and, for each console switch, the two-tick change of the true f_sur across it
against the largest one within 0.5 s around it.

    .venv/bin/python scripts/scheduling_compare.py
"""

from __future__ import annotations

import json

from sim.scheduling import run_ramp, switch_steps

KEYS = (
    "tracking_error_master_max_mm",
    "tracking_error_slave_max_mm",
    "f_env_peak_n",
    "contact_loss_fraction",
    "hf_attenuation_db",
    "hf_attenuation_true_db",
    "slave_deviation_hf_rms_mm",
)


def main() -> None:
    for schedule in (False, True):
        result, switches = run_ramp(schedule)
        m = result.metrics(realtime_factor=0.0)
        print("schedule" if schedule else "fixed", json.dumps({k: m[k] for k in KEYS}))
        for name, got in switches.items():
            bands = [(k * result.config.dt, b.hr_min_bpm, b.hr_max_bpm) for k, b in got]
            print(f"  {name} switches (t, band):", bands)
        steps = switch_steps(result, [k for k, _ in switches["console"]])
        print("  console switch f_sur steps:", json.dumps(steps))


if __name__ == "__main__":
    main()
