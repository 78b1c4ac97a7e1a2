"""The trocar plant (sim.trocar) against hand-computed values and another integrator: LuGre's
steady sliding is the Stribeck curve, its pre-sliding a spring of sigma0, the exact bristle
update matches an ODE solver; on the lab slave the port's force reaches the joints as -J_x^T F
and the wrist sensor (only it) reads it."""

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from common.errors import ConfigError
from sim.scenario import load_config, slave_device
from sim.trocar import LuGre, TrocarConfig

CFG = TrocarConfig(enabled=True)


def _slide(lugre: LuGre, v: float, seconds: float, h: float = 2.5e-4) -> float:
    for _ in range(int(round(seconds / h))):
        lugre.advance(v, h)
    return lugre.force(v)


@pytest.mark.parametrize(
    "v, expected",
    [
        (0.02, 1.0 + 0.5 * math.exp(-4.0) + 2.0 * 0.02),  # (v/v_s)^2 = 4
        (-0.01, -(1.0 + 0.5 * math.exp(-1.0)) - 0.02),
        (0.001, 1.0 + 0.5 * math.exp(-0.01) + 0.002),  # a start: near F_s, the spike
        (0.1, 1.0 + 0.5 * math.exp(-100.0) + 0.2),  # fast: F_c + b v
    ],
)
def test_steady_sliding_is_the_stribeck_curve(v, expected):
    lugre = LuGre(CFG)
    assert _slide(lugre, v, 2.0) == pytest.approx(expected, rel=1e-9)
    assert CFG.steady(v) == pytest.approx(expected, rel=1e-12)


def test_presliding_is_a_spring_of_sigma0():
    """1 um of motion from rest at 1 mm/s: z = (g / sigma0)(1 - exp(-sigma0 x / g)), within 1 %
    of x itself; once the motion stops F = sigma0 z (20 mN, far below F_c: the tool sticks)."""
    lugre = LuGre(CFG)
    _slide(lugre, 1e-3, 1e-3)  # 1 mm/s for 1 ms
    g = CFG.level(1e-3)
    assert lugre.z == pytest.approx(g / 2e4 * (1.0 - math.exp(-2e4 * 1e-6 / g)), rel=1e-12)
    assert lugre.z == pytest.approx(1e-6, rel=0.01)
    assert lugre.force(0.0) == pytest.approx(2e4 * lugre.z, rel=1e-12)


def test_exact_bristle_update_matches_an_ode_solver():
    """A velocity reversal v(t) = 0.03 cos(2 pi t) held piecewise constant per step, against
    solve_ivp on the same piecewise-constant input (one step of 1 ms: 4x the plant's substep)."""
    h, n = 1e-3, 700
    lugre, zs = LuGre(CFG), []
    z = 0.0
    for i in range(n):
        v = 0.03 * math.cos(2 * math.pi * i * h)
        lugre.advance(v, h)
        sol = solve_ivp(
            lambda _t, y, v=v: [v - CFG.bristle_stiffness * abs(v) / CFG.level(v) * y[0]],
            (0.0, h),
            [z],
            rtol=1e-10,
            atol=1e-14,
        )
        z = float(sol.y[0, -1])
        zs.append((lugre.z, z))
    got, want = np.array(zs).T
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-12)


@pytest.fixture(scope="module")
def slaves():
    """The lab slave with the trocar, sensor at the wrist and at the tip, moved a little."""
    out = {}
    for sensor in ("wrist", "tip"):
        dev = slave_device(load_config("trocar", [f"trocar.sensor={sensor!r}"]))
        for _ in range(30):
            dev.write(np.array([0.3, -0.1]))
        out[sensor] = dev
    return out


def test_wrist_sensor_reads_tissue_plus_trocar_and_tip_sensor_tissue_only(slaves):
    for sensor, dev in slaves.items():
        p = dev.plant
        f_fric = p.friction_force()
        assert abs(f_fric) > 0.1  # the tool is sliding
        sensed_extra = p.true_force()[0] - p._f_env[0]
        assert sensed_extra == pytest.approx(f_fric if sensor == "wrist" else 0.0, abs=1e-12)


def test_port_force_reaches_the_joints_as_minus_jacobian_transpose(slaves):
    """qfrc_applied with the trocar minus without it = -J_x^T F, J_x from MuJoCo's own
    mj_jacSite at the tip and F from the tip velocity J_x q' (both recomputed here)."""
    p = slaves["wrist"].plant
    m, d = p.model, p.data
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jac, None, m.site("tool_tip").id)
    n = p.n
    v_tip = float(jac[0, :n] @ d.qvel[:n])
    f = LuGre(CFG)
    f.z = p.lugre.z
    expected = -f.force(v_tip) * jac[0, :n]
    tau = np.zeros(n)
    super(type(p), p)._apply_torque(tau)
    without = d.qfrc_applied[:n].copy()
    z = p.lugre.z
    p._apply_torque(tau)
    p.lugre.z = z
    np.testing.assert_allclose(d.qfrc_applied[:n] - without, expected, rtol=1e-9, atol=1e-12)


def test_trocar_needs_the_lab_plant():
    with pytest.raises(ConfigError, match="trocar.enabled"):
        slave_device(load_config("trocar", ["plant.profile='ideal'"]))
