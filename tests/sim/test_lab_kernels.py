"""The lab plant's compiled kernels (sim.lab, sim.lab_plant; common.jit) against their references
on random inputs: encoder quantisation (half steps included), the driver's velocity filter, the
force sensor's chain (the same noise drawn), the Stribeck joints with the disturbance, the grip,
the heart's harmonic sums (and a period's substep states), the surgeon's tremor and its hand
force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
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
@given(t=st.floats(0.0, 600.0), rate=st.floats(40.0, 180.0), resp=st.floats(0.0, 5.0),
       hrv=st.sampled_from([0.0, 0.1]), n=st.integers(1, 8), seed=st.integers(0, 99))  # fmt: skip
def test_heart_stage_states_compiled_equal_the_reference_loop(t, rate, resp, hrv, n, seed):
    """One period's substep states in one call (a regular rhythm compiled whole; an irregular one
    through ``state``) against the reference loop of ``state`` calls, bit for bit."""
    from sim.heart import HeartConfig, HeartMotion

    cfg, h = HeartConfig(rate_bpm=rate, respiration_mm=resp, hrv_fraction=hrv), DT / n
    with jit.using("reference"):
        ref = HeartMotion(cfg, seed)
    with jit.using("compiled"):
        fast = HeartMotion(cfg, seed)
    x, v = np.empty(n), np.empty(n)
    fast.stage_states(t, h, x, v)
    want, ti = [], t
    for _ in range(n):
        ti += h
        want.append(ref.state(ti)[:2])
    assert list(zip(x.tolist(), v.tolist(), strict=True)) == want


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
    keep the references' operation order, common.ordered's for every product). Contact is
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


@pytest.mark.parametrize("role", ["master", "slave", "trocar"])
def test_the_compiled_substep_loop_equals_the_python_loop_bit_for_bit(role, monkeypatch):
    """sim.mjc: LabMaster / LabSlave (and TrocarSlave) run their substeps as one kernel calling
    MuJoCo by symbol. A closed-loop run (table1 6 s, or trocar 14 s) records every torque its plant
    is given and the plant's state after it; a second plant of the same config, on the
    per-substep Python loop, is given the same torques: the whole MjData state, the plant's
    time, its forces (and the trocar's bristle state) agree bit for bit after every period,
    through the approach and the contact with the beating tissue."""
    from sim import mjc
    from sim.lab_plant import LabMaster, LabSlave
    from sim.lockstep import run
    from sim.scenario import load_config, master_device, slave_device
    from sim.trocar import TrocarSlave

    if not mjc.AVAILABLE:
        pytest.skip("libmujoco not found in the mujoco package")
    # long enough for the tool to reach the tissue (table1 ~5.9 s; trocar ~12.8 s, after the
    # surgeon works the tool through the port)
    seconds = 14 if role == "trocar" else 6
    cfg = load_config("trocar" if role == "trocar" else "table1", [f"duration_s={seconds}"])
    cls = {"master": LabMaster, "slave": LabSlave, "trocar": TrocarSlave}[role]
    make = master_device if role == "master" else slave_device

    def outputs(plant):
        out = [*_state(plant), plant.true_force()]
        if role != "master":
            out.append(plant.contact_force())
        if role == "trocar":
            out.append(np.array([plant.lugre.z]))
        return out

    seen, write = [], cls.write

    def recording(self, tau):
        write(self, tau)
        if type(self) is cls:
            assert self._round
            seen.append((tau.copy(), outputs(self)))

    with jit.using("compiled"):
        monkeypatch.setattr(cls, "write", recording)
        run(cfg)
        monkeypatch.undo()
        loop = make(cfg).plant
    loop._round = False
    assert len(seen) == seconds * 1000
    for i, (tau, fused) in enumerate(seen):
        loop.write(tau)
        for a, b in zip(fused, outputs(loop), strict=True):
            assert np.array_equal(a, b), i
    if role != "master":  # the tissue force was exercised
        assert any(out[-2 if role == "trocar" else -1][0] > 0.0 for _, out in seen)


def test_a_plant_that_changes_a_substep_keeps_the_python_loop():
    """A subclass overriding a piece of the substep that the compiled loop does not reproduce
    is run by the Python loop (the kernel would skip its override)."""
    from sim.lab_plant import LabSlave
    from sim.scenario import load_config, slave_device

    class Pushed(LabSlave):
        def _drive_stage(self) -> None:
            super()._drive_stage()

    with jit.using("compiled"):
        plant = slave_device(load_config("table1")).plant
        args = (plant.heart, plant.dt, np.random.default_rng(0))
        assert LabSlave(*args, lab=plant.lab)._round  # the same build, not overridden
        assert not Pushed(*args, lab=plant.lab)._round


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 99), wall=st.floats(0.061, 0.07), comp=st.sampled_from([0.0, 0.5]))
def test_surgeon_step_compiled_equals_reference_through_its_phases(seed, wall, comp):
    """The surgeon's compiled hand force (tremor, intent and muscle force in one kernel) against
    its reference loop: both are given the same handle states and felt forces (a hand mass pushed
    by the reference's force into a spring wall along the approach axis) through approach,
    contact, hold, retract and idle, with and without manual compensation; force, intent and
    phase agree bit for bit every period."""
    from sim.surgeon import Surgeon, SurgeonConfig

    # the wall lies past the approach move (0.06 m): the creep meets it once sensing is armed
    cfg = SurgeonConfig(start_delay_s=0.05, approach_s=0.2, contact_timeout_s=3.0,
                        creep_speed_m_s=0.02,
                        settle_s=0.05, settle_window_s=0.02, settle_max_s=0.15, hold_s=0.1,
                        retract_s=0.1, idle_s=0.05, reposition_s=0.1, cycles=2,
                        reaction_delay_s=0.01, contact_threshold_n=0.05,
                        manual_compensation=comp)  # fmt: skip
    axis = np.asarray(cfg.approach_axis, dtype=float)
    sight = lambda t: 0.003 * math.sin(2 * math.pi * 1.2 * t)  # noqa: E731
    with jit.using("reference"):
        ref = Surgeon(cfg, np.random.default_rng(seed), DT, np.zeros(3), sight=sight)
    with jit.using("compiled"):
        fast = Surgeon(cfg, np.random.default_rng(seed), DT, np.zeros(3), sight=sight)
    x, v, m, phases = np.zeros(3), np.zeros(3), cfg.hand_mass_kg, set()
    for i in range(2200):
        t = i * DT
        depth = float(x @ axis) - wall
        felt = -300.0 * max(depth, 0.0) * axis  # the wall's force on the hand, along -axis
        f_ref = ref.step(t, x, v, felt)
        assert fast.step(t, x.copy(), v.copy(), felt.copy()).tolist() == f_ref.tolist(), i
        assert fast._intent == ref._intent and fast.phase == ref.phase, i
        phases.add(ref.phase)
        v = v + DT * (f_ref + felt) / m
        x = x + DT * v
    assert {"approach", "contact", "hold", "retract", "idle"} <= phases, phases
