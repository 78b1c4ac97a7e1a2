"""The package structure of docs/design: no import circles anywhere (function-local imports count
too), runtime/ never imports sim or bht, common/ only itself, the benchmarks never the command
line or the demo. The import graph is grimp's (the engine of import-linter), built from the
sources."""

from __future__ import annotations

import grimp
import pytest

PACKAGES = ("bht", "common", "console", "runtime", "sim", "slave_station")


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph(*PACKAGES)


def test_no_module_imports_itself_through_others(graph):
    circles = sorted(
        (a, b)
        for a in graph.modules
        for b in graph.find_modules_directly_imported_by(a)
        if graph.find_shortest_chain(importer=b, imported=a)
    )
    assert circles == []


@pytest.mark.parametrize(
    ("importer", "forbidden"),
    [
        ("runtime", ("sim", "bht")),
        ("common", ("bht", "console", "runtime", "sim", "slave_station")),
        ("console", ("bht", "sim", "slave_station")),
        ("slave_station", ("bht", "sim", "console")),
        ("sim", ("bht",)),
        ("bht.bench", ("bht.cli", "bht.demo")),
    ],
)
def test_layers(graph, importer, forbidden):
    chains = {
        f: graph.find_shortest_chains(importer=importer, imported=f, as_packages=True)
        for f in forbidden
    }
    assert {f: c for f, c in chains.items() if c} == {}
