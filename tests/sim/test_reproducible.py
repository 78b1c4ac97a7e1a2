"""A run's numbers do not depend on which BLAS kernel or SIMD path the machine picks (common.ordered).

OpenBLAS chooses its kernels by the CPU at run time, and OPENBLAS_CORETYPE overrides the choice;
NPY_DISABLE_CPU_FEATURES turns NumPy's dispatched SIMD loops off. Each variant below runs in its
own process (both are read when the libraries load) and prints two digests: a control of plain
NumPy products, which must change (else the variable had no effect here and the check would
prove nothing: skipped), and the tables of short closed-loop runs plus the heart-rate
estimator's YIN difference, which must not. The runs are table2 (whose impedance models come
from common.ordered.expm, where SciPy's expm gave other bits), table1 and trocar (the RLS
identification of the port's friction runs in its first second).
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHILD = """
import hashlib, sys
import numpy as np
from common.heart_rate import yin_difference
from sim.lockstep import run
from sim.scenario import load_config

rng = np.random.default_rng(7)
control = hashlib.sha256()
for n in (3, 5, 8, 12, 36, 64, 100, 257):  # the BLAS's products: these change with its kernel
    A, b = rng.normal(size=(3, n)), rng.normal(size=n)
    control.update((A @ b).tobytes() + np.dot(b, b).tobytes() + (b @ A.T).tobytes())
control.update(np.tanh(rng.normal(size=1000) * 3).tobytes())  # a SIMD loop of NumPy's (AVX2 here)
tables = hashlib.sha256()
for name in ("table2", "table1", "trocar"):
    r = run(load_config(name, ["duration_s=1.2"]))
    for t in (r.console, r.slave, r.truth):
        tables.update(np.ascontiguousarray(t).tobytes())
signal = np.sin(np.arange(600) * 0.11) + 0.1 * rng.normal(size=600)
tables.update(yin_difference(signal, 200, 300).tobytes())
print(control.hexdigest(), tables.hexdigest())
"""
VARIANTS = {
    "BLAS kernel Sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "BLAS kernel Prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "NumPy without AVX2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
}

pytestmark = pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64"), reason="the variants name x86-64 kernels"
)


def _digests(extra: dict[str, str]) -> tuple[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")
    }
    env.update(extra)
    out = subprocess.run(
        [sys.executable, "-c", CHILD],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    control, tables = out.stdout.split()[-2:]
    return control, tables


@pytest.fixture(scope="module")
def default() -> tuple[str, str]:
    return _digests({})


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_the_tables_are_the_same_bits_with_another_kernel(default, variant):
    control, tables = _digests(VARIANTS[variant])
    if control == default[0]:
        pytest.skip(f"{variant}: NumPy's own products did not change here, so the check is void")
    assert tables == default[1], f"{variant} changed a run's tables"
