"""The lab plant's compiled kernels (sim.lab, sim.lab_plant; common.jit) against their references
on random inputs: encoder quantisation (half steps included), the driver's velocity filter, the
force sensor's chain (the same noise drawn), and the Stribeck joints with the disturbance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from common import jit
from sim import lab
from sim.plant import Disturbance
from tests.station_checks import SETTINGS, vec

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not importable")
DT = 1e-3
steps = vec(3, st.sampled_from([0.0, 1e-4, 2.19e-5, 1.0 / 320.0]))


@SETTINGS
@given(x=vec(3, st.floats(-4.0, 4.0)), step=steps, half=st.booleans())
def test_quantise_compiled_equals_reference_bit_for_bit(x, step, half):
    if half:  # exactly between two levels: both round half to even
        safe = np.where(step > 0, step, 1.0)
        x = np.where(step > 0, (np.floor(x / safe) + 0.5) * safe, x)
    assert np.array_equal(lab.quantise(x, step), lab.quantise_compiled(x, step))


@SETTINGS
@given(qs=st.lists(vec(2, st.floats(-3.0, 3.0)), min_size=1, max_size=6))
def test_velocity_estimator_compiled_equals_reference(qs):
    with jit.using("reference"):
        ref = lab.VelocityEstimator(200.0, DT, qs[0])
    with jit.using("compiled"):
        fast = lab.VelocityEstimator(200.0, DT, qs[0])
    assert fast.compiled and not ref.compiled
    for q in qs:
        assert np.array_equal(ref.update(q), fast.update(q))


@SETTINGS
@given(fs=st.lists(vec(2, st.floats(-5.0, 5.0)), min_size=1, max_size=6), seed=st.integers(0, 99))
def test_force_sensor_compiled_equals_reference(fs, seed):
    cfg = lab.ForceSensorConfig()
    with jit.using("reference"):
        ref = lab.ForceSensor(cfg, 2, DT, np.random.default_rng(seed))
    with jit.using("compiled"):
        fast = lab.ForceSensor(cfg, 2, DT, np.random.default_rng(seed))
    for f in fs:
        assert np.array_equal(ref.update(f), fast.update(f))


@SETTINGS
@given(qvel=vec(3, st.floats(-2.0, 2.0)), t=st.floats(0.0, 100.0), seed=st.integers(0, 99))
def test_stribeck_joints_kernel_equals_reference(qvel, t, seed):
    f = lab.MASTER_LAB.friction
    dist = Disturbance(0.005, 0.3, np.random.default_rng(seed).uniform(0, 2 * math.pi, 3))
    ref = [-lab.stribeck(v, f) + d for v, d in zip(qvel.tolist(), dist.values(t), strict=True)]
    out = np.empty(3)
    wt = 2 * math.pi * dist.freq_hz * t
    lab.stribeck_joints_kernel(qvel, dist.phases, wt, dist.amplitude, f.coulomb, f.static,
                               f.stribeck_velocity, f.exponent, f.viscous, f.v_eps, out)  # fmt: skip
    assert out.tolist() == ref


@pytest.mark.parametrize("scenario", ["table1", "dfr"])
def test_lockstep_tables_are_the_same_on_both_paths(scenario):
    """Every kernel at once (stations and lab plants): the telemetry and truth tables of the
    first 1.5 s (the approach, before contact) agree bit for bit, NaN slots included (the kernels
    keep the references' operation order; NumPy keeps the regressor products). Contact is
    covered by the golden metrics of the 40 s scenarios (tests/sim/test_experiments.py), which
    both paths must give."""
    from sim.lockstep import run
    from sim.scenario import load_config

    cfg = load_config(scenario, ["duration_s=1.5"])
    with jit.using("reference"):
        ref = run(cfg)
    with jit.using("compiled"):
        fast = run(cfg)
    for name in ("console", "slave", "truth"):
        a, b = getattr(ref, name), getattr(fast, name)
        assert np.array_equal(a, b, equal_nan=True), name
