"""The lab plant's elements (sim.lab, sim.lab_plant), each against something independent of it:
the vendor resolution through the plant's own Jacobian, the closed-form frequency response of the
velocity filter, an impulse through the delay line, MuJoCo's forward dynamics for the apparent tip
mass, hand-computed Stribeck values, the plant's joint geometry for the model error."""

import math

import mujoco
import numpy as np
import pytest

from common.dynamics import RobotDynamics
from sim.lab import (
    ForceSensor,
    ForceSensorConfig,
    StribeckConfig,
    TorqueDelay,
    VelocityEstimator,
    lowpass_coefficient,
    reshape_inertia,
    stribeck,
    velocity_lag_s,
)
from sim.lockstep import run
from sim.robots import MASTER, SLAVE
from sim.scenario import build_console, build_slave, load_config

DT = 1e-3


def _lab(*overrides: str):
    return load_config("table1", ["plant.profile=lab", *overrides])


# ---- encoders ------------------------------------------------------------------------------
def test_master_encoder_count_moves_the_tip_by_the_vendor_resolution():
    """One count of each joint moves the handle 0.03 mm (PHANToM Premium 1.5 nominal) at home,
    measured with the plant's own (miscalibrated) Jacobian: within 1 % (the 1 mm link error)."""
    _, dev = build_console(_lab())
    p = dev.plant
    J = np.zeros((3, p.model.nv))
    mujoco.mj_jacSite(p.model, p.data, J, None, p.model.site(MASTER.ee_site).id)
    # the yaw joint's lever is the horizontal reach l1 (upper arm) at home
    for j in range(3):
        tip_step = np.linalg.norm(J[:, j]) * dev.step[j]
        assert tip_step == pytest.approx(0.03e-3, rel=0.01), j


def test_encoder_reading_is_on_the_grid_and_within_half_a_count():
    _, dev = build_slave(_lab())
    p = dev.plant
    rng = np.random.default_rng(1)
    assert 2 * math.pi / dev.step[0] == pytest.approx(4096 * 70)
    for _ in range(20):
        p.data.qpos[:2] = rng.uniform(-1, 1, 2)
        q_true = p.data.qpos[:2].copy()
        q = dev.angles()
        counts = q / dev.step
        assert np.allclose(counts, np.round(counts), atol=1e-6)
        assert np.all(np.abs(q - q_true) <= dev.step / 2 + 1e-15)


def test_driver_never_reports_mujoco_velocity():
    """A plant velocity with no change of angle does not show in the reading."""
    _, dev = build_slave(_lab())
    dev.plant.data.qvel[:2] = (100.0, -50.0)
    assert np.all(dev.read().v == 0.0)


# ---- velocity estimator --------------------------------------------------------------------
@pytest.mark.parametrize("cutoff_hz", [200.0, 100.0])
@pytest.mark.parametrize("f_hz", [1.17, 20.0, 150.0])
def test_velocity_filter_gain_and_phase_match_its_transfer_function(cutoff_hz, f_hz):
    """Steady-state response to q = sin(w t), fitted by least squares, against
    H(z) = (1-a)(1-z^-1) / (dt (1 - a z^-1)) at z = e^{j w dt} (and, for the low frequency, the
    lag dt/2 + a dt/(1-a) that docs/plant.md states)."""
    w = 2 * math.pi * f_hz
    est = VelocityEstimator(cutoff_hz, DT, np.zeros(1))
    k = np.arange(6000)
    out = np.array([est.update(np.array([math.sin(w * i * DT)]))[0] for i in k])
    tail = k >= 3000
    basis = np.column_stack([np.sin(w * k * DT), np.cos(w * k * DT)])[tail]
    (s, c), *_ = np.linalg.lstsq(basis, out[tail], rcond=None)
    measured = complex(s, c)  # out = Re(measured * e^{j w t}) / j ... as sin/cos amplitudes
    a = lowpass_coefficient(cutoff_hz, DT)
    z = np.exp(1j * w * DT)
    H = (1 - a) * (1 - 1 / z) / (DT * (1 - a / z))
    # sin input: output = |H| sin(w t + arg H) = Re(H) sin + Im(H) cos
    assert measured.real == pytest.approx(H.real, rel=1e-6, abs=1e-9)
    assert measured.imag == pytest.approx(H.imag, rel=1e-6, abs=1e-9)
    if f_hz < 2.0:
        lag = -(np.angle(H) - math.pi / 2) / w  # against the ideal differentiator j w
        assert lag == pytest.approx(velocity_lag_s(cutoff_hz, DT), rel=0.01)


def test_halved_cutoff_doubled_noise_and_two_periods_reach_the_drivers():
    cfg = _lab(
        "plant.master.velocity_cutoff_hz=100.0",
        "plant.slave.force_sensor.noise_std_n=0.006",
        "plant.actuation_delay_ticks=2",
    )
    (_, mdev), (_, sdev) = build_console(cfg), build_slave(cfg)
    assert mdev.velocity.a == pytest.approx(math.exp(-2 * math.pi * 100.0 * DT))
    assert sdev.velocity.a == pytest.approx(math.exp(-2 * math.pi * 200.0 * DT))
    assert velocity_lag_s(100.0, DT) > velocity_lag_s(200.0, DT)
    assert sdev.sensor.cfg.noise_std_n == 0.006 and mdev.sensor.cfg.noise_std_n == 0.003
    assert mdev.delay.ticks == 2 and sdev.delay.ticks == 2


# ---- force sensor --------------------------------------------------------------------------
def test_force_sensor_bias_noise_and_quantisation():
    cfg = ForceSensorConfig(noise_std_n=0.003, bias_n=0.02, resolution_n=1 / 320)
    sensor = ForceSensor(cfg, 2, DT, np.random.default_rng(0))
    raw = np.array([sensor.raw(np.array([0.5, -0.3])) for _ in range(20000)])
    steps = raw * 320
    assert np.allclose(steps, np.round(steps), atol=1e-9)  # on the ADC grid
    assert np.all(np.abs(sensor.bias) <= 0.02)
    assert np.allclose(raw.mean(axis=0), [0.5, -0.3] + sensor.bias, atol=3e-4)
    # quantised Gaussian noise: variance sigma^2 + step^2 / 12 (Sheppard)
    expect = math.sqrt(0.003**2 + (1 / 320) ** 2 / 12)
    assert np.allclose(raw.std(axis=0), expect, rtol=0.05)


def test_doubling_the_force_noise_doubles_the_raw_noise():
    stds = []
    for sigma in (0.003, 0.006):
        cfg = ForceSensorConfig(noise_std_n=sigma, bias_n=0.0, resolution_n=0.0)
        sensor = ForceSensor(cfg, 1, DT, np.random.default_rng(3))
        stds.append(np.std([sensor.raw(np.zeros(1))[0] for _ in range(20000)]))
    assert stds[1] / stds[0] == pytest.approx(2.0, rel=1e-9)  # same draws, twice the scale


def test_force_filter_step_response_is_first_order():
    cfg = ForceSensorConfig(noise_std_n=0.0, bias_n=0.0, resolution_n=0.0, cutoff_hz=50.0)
    sensor = ForceSensor(cfg, 1, DT, np.random.default_rng(0))
    sensor.update(np.zeros(1))
    y = [sensor.update(np.ones(1))[0] for _ in range(200)]
    tau_s = 1 / (2 * math.pi * 50.0)
    # the step-invariant first-order filter equals the continuous response at the samples
    expect = [1 - math.exp(-(i + 1) * DT / tau_s) for i in range(200)]
    assert np.allclose(y, expect, atol=1e-12)


# ---- delay, zero-order hold, substeps ------------------------------------------------------
@pytest.mark.parametrize("ticks", [1, 2])
def test_torque_impulse_acts_the_given_periods_later_over_one_whole_period(ticks):
    """An impulse written at tick 0 is held over tick `ticks` and only then; the joint
    velocity it adds equals M^-1 tau dt (momentum), appearing at that tick."""
    cfg = _lab(
        f"plant.actuation_delay_ticks={ticks}",
        "slave.plant.disturbance=0.0",
        "plant.slave.friction.coulomb=0.0",
        "plant.slave.friction.static=0.0",
        "plant.slave.friction.viscous=0.0",
    )
    _, dev = build_slave(cfg)
    p = dev.plant
    tau = np.array([0.5, -0.2])
    ctrl, vel = [], [p.data.qvel[:2].copy()]
    M = np.zeros((p.model.nv, p.model.nv))
    mujoco.mj_fullM(p.model, p.data, M)
    for i in range(ticks + 3):
        dev.write(tau if i == 0 else np.zeros(2))
        ctrl.append(p.data.ctrl[:2].copy())
        vel.append(p.data.qvel[:2].copy())
    for i, c in enumerate(ctrl):
        assert np.allclose(c, tau if i == ticks else 0.0), i
    dv = np.diff(vel, axis=0)
    assert np.allclose(dv[:ticks], 0.0, atol=1e-12)
    assert np.allclose(dv[ticks], np.linalg.solve(M[:2, :2], tau) * DT, rtol=0.02)


def test_delay_line_returns_zeros_first_then_the_sequence():
    line = TorqueDelay(2, 1)
    out = [line.push(np.array([float(i + 1)]))[0] for i in range(5)]
    assert out == [0.0, 0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize("substeps", [4, 8])
def test_substeps_from_ctrl_dt_and_sim_dt(substeps):
    _, dev = build_slave(_lab(f"plant.substeps={substeps}"))
    p = dev.plant
    assert p.model.opt.timestep == pytest.approx(DT / substeps)
    assert 1.0 / p.model.opt.timestep >= 4000.0
    dev.write(np.zeros(2))
    assert p.data.time == pytest.approx(DT)  # `substeps` MuJoCo steps per control period
    assert round(p.data.time / p.model.opt.timestep) == substeps


# ---- reflected inertia -----------------------------------------------------------------------
def test_apparent_tip_mass_is_realistic_and_matches_forward_dynamics():
    """Lambda = (J M^-1 J^T)^-1 of the arm (hand excluded) at home: every direction below the
    vendor's 75 g and above the 13 g of the arm without rotor inertia; and MuJoCo's own forward
    dynamics, pushed at the handle by f, accelerates it by J M^-1 J^T f."""
    _, dev = build_console(_lab())
    p = dev.plant
    m, d = p.model, p.data
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    J = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, J, None, m.site(MASTER.ee_site).id)
    Minv_arm = np.linalg.inv(M[:3, :3])
    Lambda = np.linalg.inv(J[:, :3] @ Minv_arm @ J[:, :3].T)
    eig = np.linalg.eigvalsh(Lambda)
    assert eig.max() < 0.075 and eig.min() > 0.015
    # forward dynamics: gravity off, at rest, a 1 N push on the stylus (CoM = handle site)
    m.opt.gravity[:] = 0.0
    d.qvel[:] = 0.0
    d.qfrc_applied[:] = 0.0
    d.xfrc_applied[:] = 0.0
    d.ctrl[:] = 0.0
    f = np.array([1.0, 0.5, -0.3])
    d.xfrc_applied[m.body("stylus").id, :3] = f
    mujoco.mj_forward(m, d)
    acc = J[:, :3] @ d.qacc[:3]
    assert np.allclose(acc, J[:, :3] @ Minv_arm @ J[:, :3].T @ f, rtol=1e-6)


# ---- friction --------------------------------------------------------------------------------
def test_stribeck_against_hand_computed_values():
    f = StribeckConfig(coulomb=0.02, static=0.04, stribeck_velocity=0.05, viscous=0.03)
    # v = v_s: F_c + (F_s - F_c)/e + b v_s = 0.02 + 0.02 * 0.3678794 + 0.0015
    assert stribeck(0.05, f) == pytest.approx(0.0288575888, rel=1e-8)
    # far above v_s: Coulomb + viscous
    assert stribeck(0.5, f) == pytest.approx(0.02 + 0.015, rel=1e-8)
    # odd; near zero the smoothed sign, slope F_s / v_eps + b
    assert stribeck(-0.05, f) == -stribeck(0.05, f)
    assert stribeck(1e-7, f) / 1e-7 == pytest.approx(0.04 / 1e-3 + 0.03, rel=1e-3)


def test_stribeck_is_not_in_the_span_of_the_regressor_friction_columns():
    """The controllers' friction columns (v, sgn v) cannot represent the plant's friction: the
    least-squares fit over 0.01-1 rad/s leaves a residual of a tenth of F_s - F_c at least."""
    f = StribeckConfig(coulomb=0.02, static=0.04, viscous=0.03)
    v = np.linspace(0.01, 1.0, 200)
    y = np.array([stribeck(x, f) for x in v])
    A = np.column_stack([v, np.tanh(v / f.v_eps)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    assert np.max(np.abs(A @ coef - y)) > 0.1 * (f.static - f.coulomb)


def test_smoothed_friction_is_a_stable_explicit_damper_at_the_substep():
    """Near v = 0 the smoothed sign is a damper of slope F_s / v_eps + b, applied explicitly
    (qfrc_applied); h lambda_max(M^-1) slope < 2 is the explicit-Euler bound, kept with margin."""
    cfg = _lab()
    for build in (build_console, build_slave):
        _, dev = build(cfg)
        p = dev.plant
        M = np.zeros((p.model.nv, p.model.nv))
        mujoco.mj_fullM(p.model, p.data, M)
        f = p.lab.friction
        slope = f.static / f.v_eps + f.viscous
        lam = np.linalg.eigvalsh(np.linalg.inv(M[: p.n, : p.n])).max()
        assert p.model.opt.timestep * lam * slope < 1.5


def test_plant_applies_stribeck_friction():
    _, dev = build_slave(_lab("slave.plant.disturbance=0.0"))
    p = dev.plant
    p.data.qvel[:2] = (0.05, -0.3)
    p._apply_torque(np.zeros(2))
    f = p.lab.friction
    assert np.allclose(p.data.qfrc_applied[:2], [-stribeck(0.05, f), -stribeck(-0.3, f)])


# ---- model error -----------------------------------------------------------------------------
def test_plant_links_differ_from_the_nominal_by_the_calibration_error():
    """The plant's joint-to-joint distances are the nominal ones +/- 1 mm, so its tip is where
    the controllers' (nominal) kinematics do not put it."""
    for build, spec, pairs in (
        (build_console, MASTER, (("upper_arm", "forearm", 0.215), ("forearm", "stylus", 0.170))),
        (build_slave, SLAVE, (("link1", "link2", 0.25), ("link2", "tip_body", 0.25))),
    ):
        _, dev = build(_lab())
        p = dev.plant
        mujoco.mj_kinematics(p.model, p.data)
        for a, b, nominal in pairs:
            length = np.linalg.norm(p.data.body(b).xpos - p.data.body(a).xpos)
            assert abs(length - nominal) == pytest.approx(0.001, abs=1e-9), (a, b)
        dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes)
        q = p.data.qpos[: spec.n].copy()
        x_plant = p.data.site(spec.ee_site).xpos[: spec.k]
        gap = np.linalg.norm(dyn.task_position(q) - x_plant)
        assert 1e-4 < gap < 3e-3


def test_plant_bodies_have_shifted_com_and_a_valid_reshaped_inertia():
    nominal = mujoco.MjModel.from_xml_path(str(SLAVE.mjcf))
    _, dev = build_slave(_lab())
    m = dev.plant.model
    for name in ("link1", "link2", "tool"):
        shift = m.body(name).ipos - nominal.body(name).ipos
        assert np.linalg.norm(shift) == pytest.approx(0.003, rel=1e-6)
        assert not np.allclose(m.body(name).inertia, nominal.body(name).inertia)


def test_reshaped_inertia_keeps_the_triangle_inequality():
    rng = np.random.default_rng(0)
    rod = np.array([5.997e-5, 5.997e-5, 1e-7])  # the forearm: nearly degenerate
    for _ in range(1000):
        inertia = reshape_inertia(rod, rng.uniform(0.2, 1.8, 3))
        for i in range(3):
            assert inertia[i] <= inertia[(i + 1) % 3] + inertia[(i + 2) % 3] + 1e-18
    # factors of 1 leave it unchanged
    assert np.allclose(reshape_inertia(rod, np.ones(3)), rod)


# ---- grip --------------------------------------------------------------------------------------
def test_grip_is_a_spring_damper_between_hand_and_handle():
    """A 1 mm offset of the hand and a 0.1 m/s hand velocity with the arm at rest give
    f_sur = k 1 mm + c 0.1 m/s (k = 1000 N/m, c = 5 N s/m)."""
    _, dev = build_console(_lab())
    p = dev.plant
    p._hand_q[:] = (0.0, 0.001, 0.0)
    p._hand_v[:] = (0.1, 0.0, 0.0)
    p.data.qvel[:3] = 0.0
    mujoco.mj_step1(p.model, p.data)
    assert np.allclose(p._grip_force(), [0.5, 1.0, 0.0], atol=1e-9)


# ---- the whole lab plant -----------------------------------------------------------------------
def test_a_short_lab_run_is_finite_and_the_lab_profile_is_the_default():
    assert load_config("table1").plant.profile == "lab"
    assert load_config("table1", ["plant.profile=ideal"]).plant.profile == "ideal"
    r = run(_lab("duration_s=2.0"))
    assert np.all(np.isfinite(r.console[:, 1:8])) and np.all(np.isfinite(r.slave[:, 1:8]))
