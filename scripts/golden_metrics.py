"""Write tests/sim/golden/metrics.json: the five scenarios' metrics.json as the lockstep runner gives
them on the default plant profile (lab; realtime_factor left out, as it is the wall clock's). tests/sim/test_experiments.py pins the
runner to these values; regenerate them only when a change is meant to alter the results, and
say so in the commit.

    python scripts/golden_metrics.py [--out tests/sim/golden/metrics.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bht.bench.cli import numerics
from sim.lockstep import run
from sim.scenario import load_config

SCENARIOS = ("table1", "table2", "slave-sluggish", "master-soft", "dfr")
OUT = Path(__file__).resolve().parent.parent / "tests" / "sim" / "golden" / "metrics.json"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    golden: dict[str, object] = {"_made_on": numerics()}  # what the last bits can depend on
    for name in SCENARIOS:
        m = run(load_config(name)).metrics(realtime_factor=0.0)
        m.pop("realtime_factor")
        golden[name] = m
        print(f"{name}: done", flush=True)
    args.out.write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
