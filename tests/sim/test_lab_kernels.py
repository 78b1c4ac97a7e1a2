"""The lab plant's compiled kernels (sim.lab, sim.lab_plant; common.jit) against their references
on random inputs: encoder quantisation (half steps included), the driver's velocity filter, the
force sensor's chain (the same noise drawn), the Stribeck joints with the disturbance, the grip,
the heart's harmonic sums and the surgeon's tremor."""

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


@SETTINGS
@given(t=st.floats(0.0, 600.0), rate=st.floats(40.0, 180.0), resp=st.floats(0.0, 5.0),
       seed=st.integers(0, 99))  # fmt: skip
def test_heart_state_compiled_equals_reference(t, rate, resp, seed):
    from sim.heart import HeartConfig, HeartMotion

    cfg = HeartConfig(rate_bpm=rate, respiration_mm=resp)
    with jit.using("reference"):
        ref = HeartMotion(cfg, seed)
    with jit.using("compiled"):
        fast = HeartMotion(cfg, seed)
    assert fast._compiled and not ref._compiled
    assert fast.state(t) == ref.state(t)


@SETTINGS
@given(t=st.floats(0.0, 600.0), seed=st.integers(0, 99))
def test_tremor_compiled_equals_reference(t, seed):
    from sim.surgeon import SurgeonConfig, Tremor

    with jit.using("reference"):
        ref = Tremor(SurgeonConfig(), np.random.default_rng(seed))
    with jit.using("compiled"):
        fast = Tremor(SurgeonConfig(), np.random.default_rng(seed))
    pos, vel = fast.offset_floats(t)
    assert (list(pos), list(vel)) == ref.offset_floats(t)
    p_np, v_np = ref.offset(t)  # the vectorised form, a second algorithm: equal to rounding
    np.testing.assert_allclose(pos, p_np, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel, v_np, rtol=0, atol=1e-9)


@SETTINGS
@given(p=vec(3, st.floats(-1.0, 1.0)), v=vec(3, st.floats(-2.0, 2.0)),
       hq=vec(3, st.floats(-0.1, 0.1)), hv=vec(3, st.floats(-2.0, 2.0)),
       push=vec(3, st.floats(-20.0, 20.0)))  # fmt: skip
def test_grip_kernel_equals_reference(p, v, hq, hv, push):
    from sim.lab_plant import _grip_kernel

    home, k, c = np.array([0.1, -0.05, 0.2]), 400.0, 4.0
    f_ref = k * (home + hq - p) + c * (hv - v)  # LabMaster._grip_force with these kinematics
    stylus, hand = np.empty(3), np.empty(3)
    _grip_kernel(p, v, home, hq, hv, k, c, push, stylus, hand)
    assert stylus.tolist() == f_ref.tolist()
    assert hand.tolist() == (push - f_ref).tolist()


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


def _state(plant):
    d = plant.data
    return [d.qpos.copy(), d.qvel.copy(), d.xfrc_applied.copy(), d.qfrc_applied.copy(),
            d.sensordata.copy(), np.array([plant.t])]  # fmt: skip


@pytest.mark.parametrize("role", ["master", "slave"])
def test_the_compiled_substep_loop_equals_the_python_loop_bit_for_bit(role):
    """sim.mjc: LabMaster / LabSlave run their substeps as one kernel calling MuJoCo by symbol.
    Two plants of one config, one on that kernel and one on the per-substep loop, are driven by
    the same random torques for 3 s (the slave's tool pushed into the beating tissue, so the
    tissue force is on): the whole MjData state, the plant's time and its forces agree bit for
    bit after every period."""
    from sim import mjc
    from sim.scenario import load_config, master_device, slave_device

    if not mjc.AVAILABLE:
        pytest.skip("libmujoco not found in the mujoco package")
    cfg = load_config("table1")
    make = master_device if role == "master" else slave_device
    with jit.using("compiled"):
        fused, loop = make(cfg).plant, make(cfg).plant
    assert fused._round and loop._round
    loop._round = False
    rng = np.random.default_rng(3)
    n = 3 if role == "master" else 2
    push = np.zeros(n) if role == "master" else np.array([0.3, 0.0])  # toward the tissue (+x)
    touched = False
    for i in range(3000):
        tau = push + 0.05 * rng.standard_normal(n)
        fused.write(tau)
        loop.write(tau)
        for a, b in zip(_state(fused), _state(loop), strict=True):
            assert np.array_equal(a, b), i
        assert np.array_equal(fused.true_force(), loop.true_force()), i
        if role == "slave":
            assert np.array_equal(fused.contact_force(), loop.contact_force()), i
            assert fused._heart == loop._heart, i
            touched |= fused.contact_force()[0] > 0.0
    assert role == "master" or touched  # the tissue force was exercised


def test_a_plant_that_changes_a_substep_keeps_the_python_loop():
    """A subclass overriding a piece of the substep (the trocar's joint torque) is not run by
    the compiled loop, which would skip its override."""
    from sim.scenario import load_config, slave_device

    with jit.using("compiled"):
        plant = slave_device(load_config("trocar")).plant
    assert type(plant).__name__ == "TrocarSlave" and not plant._round
