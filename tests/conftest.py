"""How `make test` spreads the suite over the machine's cores (pytest-xdist).

`make test` runs the suite in two passes:

1. `pytest -n auto --dist loadgroup --no-loadscope-reorder -m "not live"`: the in-process
   tests, spread over the cores. A module with a module- or session-scoped fixture (a set of
   experiment runs) is one xdist group, so that the fixture is built once and not once per
   worker; every other test is spread on its own.
2. `pytest -m live`: the tests that start station processes, Zenoh sessions, routers, network
   namespaces or viewers, one after another on an otherwise quiet machine, as a lab would run the
   stations: their 1 kHz loops each want a core, and free_ports hands out ports that are free
   *now*, so two of them at once would compete for both.

The `live` mark is given here, by folder and file (LIVE), not in each test. Without xdist (a plain
`pytest FILE`) the groups are inert and both kinds run.

The longest in-process modules (LONGEST, by `pytest --durations`) are handed out first, so that
no core is left alone with a long simulation at the end (`make test` passes
`--no-loadscope-reorder`, which keeps this order; xdist's default orders groups by their number
of tests instead, which put the 10-minute session near the end of the pass).
"""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
# the tests that start processes talking over the network (or the viewer)
LIVE = ("distributed", "security", "bench", "cli/test_operator.py", "runtime/test_devices.py")
# the in-process modules that take longest, longest first (the rest keep their collection order)
LONGEST = (
    "sim/test_session.py",
    "sim/test_experiments.py",
    "sim/test_trocar_bounds.py",
    "common/test_braic.py",
    "sim/test_safety.py",
    "sim/test_heart_scenarios.py",
    "sim/test_lab_margin.py",
    "sim/test_scheduling_ramp.py",
)


def _is_live(rel: str) -> bool:
    return any(rel == p or rel.startswith(p + "/") for p in LIVE)


def _has_shared_fixture(module) -> bool:
    for obj in vars(module).values():
        marker = getattr(obj, "_fixture_function_marker", None)
        if marker is not None and marker.scope in ("module", "session"):
            return True
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank: dict[str, int] = {}
    for item in items:
        rel = Path(item.path).resolve().relative_to(HERE).as_posix()
        rank[item.nodeid] = LONGEST.index(rel) if rel in LONGEST else len(LONGEST)
        if _is_live(rel):
            item.add_marker(pytest.mark.live)
        elif item.module is not None and _has_shared_fixture(item.module):
            item.add_marker(pytest.mark.xdist_group(rel))
    items.sort(key=lambda item: rank[item.nodeid])  # stable: the rest keep their order
