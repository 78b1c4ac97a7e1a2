"""Trocar friction identification (common.trocar) against independent computations: batch
regularised least squares, the model's known parameters, hand-computed regressors; and the slave
station's use of f_env - f_fric in Eqs. (8) and (9) with BRAIC keeping the sensed force."""

import math

import numpy as np
import pytest

from common.config import PRESETS, TrocarCompensation
from common.devices import Reading
from common.messages import MasterSample, OperatingState
from common.trocar import TrocarIdentifier, rls_update
from sim.robots import SLAVE
from slave_station.station import LAYOUT, SlaveStation
from tests.station_checks import SD

DT = 1e-3
CFG = TrocarCompensation(enabled=True)
TRUTH = np.array([1.0, 0.5, 2.0])  # F_c, F_s - F_c, b


def test_rls_equals_regularised_batch_least_squares():
    """With lambda = 1, RLS from (theta0, P0) is the minimiser of
    sum (y - phi theta)^2 + (theta - theta0)' P0^-1 (theta - theta0): the normal equations."""
    rng = np.random.default_rng(1)
    Phi, y = rng.standard_normal((200, 3)), rng.standard_normal(200)
    theta0, P0 = np.array([0.3, -0.2, 0.1]), 5.0 * np.eye(3)
    theta, P = theta0.copy(), P0.copy()
    for phi, yi in zip(Phi, y, strict=True):
        theta, P = rls_update(theta, P, phi, float(yi), 1.0)
    A = Phi.T @ Phi + np.linalg.inv(P0)
    expected = np.linalg.solve(A, Phi.T @ y + np.linalg.inv(P0) @ theta0)
    np.testing.assert_allclose(theta, expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P, np.linalg.inv(A), rtol=1e-9, atol=1e-12)


def test_regressor_by_hand():
    ident = TrocarIdentifier(CFG, DT)
    v = 0.012  # (v/v_s)^2 = 1.44
    np.testing.assert_allclose(ident.regressor(v), [1.0, math.exp(-1.44), 0.012], rtol=1e-14)
    np.testing.assert_allclose(ident.regressor(-v), -ident.regressor(v), rtol=1e-14)


def _drive(ident, state, speeds, hold_s=0.3, extra_f=0.0):
    """Piecewise-constant velocities, each held hold_s; f = the model's friction (+ extra_f)."""
    for v in speeds:
        f = float(ident.regressor(v) @ TRUTH) + extra_f
        for _ in range(int(hold_s / DT)):
            state = ident.step(state, v, f)
    return state


SPEEDS = [0.006, 0.01, 0.02, 0.04, -0.008, -0.015, -0.03, 0.012, -0.05, 0.008]


@pytest.fixture(scope="module")
def free():
    """The estimate after free motion, 3 s at each speed."""
    ident = TrocarIdentifier(CFG, DT)
    return _drive(ident, ident.initial_state(), SPEEDS, hold_s=3.0)


def test_identification_converges_to_the_model_parameters(free):
    """Free motion in both directions at several speeds, the force being the model's own with
    known parameters: the estimate converges to them. What is left comes from the low-pass
    transients after each change of speed (where f_lp is not yet f(v_lp)), so it shrinks as the
    speeds are held longer."""
    assert free.identifying
    np.testing.assert_allclose(free.theta, TRUTH, rtol=1e-2)
    ident = TrocarIdentifier(CFG, DT)
    short = _drive(ident, ident.initial_state(), SPEEDS, hold_s=0.3)
    assert np.max(np.abs(free.theta - TRUTH)) < 0.2 * np.max(np.abs(short.theta - TRUTH))


def test_no_identification_below_v_min():
    """At rest and creeping below v_min nothing is learnt (pre-sliding is not the static curve)."""
    ident = TrocarIdentifier(CFG, DT)
    state = _drive(ident, ident.initial_state(), [0.0, 0.004, -0.004])
    np.testing.assert_array_equal(state.theta, np.zeros(3))
    assert state.moving_s == 0.0


def test_contact_stops_the_identification_and_keeps_the_estimate(free):
    """After warm-up, a force the model cannot explain (tissue, 0.5 N > 0.3 N) held for
    contact_s ends the identification; the estimate stays what free motion gave."""
    ident = TrocarIdentifier(CFG, DT)
    touched = _drive(ident, free, [0.01, -0.01, 0.02], extra_f=0.5)
    assert not touched.identifying
    # only the ticks before the residual had stayed over the threshold for contact_s updated it
    np.testing.assert_allclose(touched.theta, free.theta, rtol=0.01)
    later = _drive(ident, touched, SPEEDS)
    np.testing.assert_array_equal(later.theta, touched.theta)


@pytest.mark.parametrize("sigma1", [0.0, 50.0])
def test_observer_in_presliding_is_the_bristle_spring_and_damper(sigma1):
    """A 150 Hz vibration of 1 um (the chatter's frequency, deflections far below g / sigma0 =
    50 um): LuGre's pre-sliding limit is the linear spring-damper sigma0 x + (sigma1 + b) v, so
    the observer must carry sigma1; without it the residual is the damper sigma1 v that drove
    the chatter at the heart's reversals (docs/trocar.md)."""
    h = DT / 10
    ident = TrocarIdentifier(CFG.model_copy(update={"bristle_damping": sigma1}), h)
    state = ident.initial_state(TRUTH)._replace(identifying=False)
    w, amp = 2 * math.pi * 150.0, 1e-6
    t = np.arange(1, 2001) * h
    x = amp * np.sin(w * t)
    v = amp * w * np.cos(w * (t - h / 2))  # held over (t - h, t]: its integral is x(t) - x(t - h)
    got = np.empty(t.size)
    for i, vi in enumerate(v.tolist()):
        state = ident.step(state, vi, 0.0)
        got[i] = ident.observed(state, vi)
    linear = 2e4 * x + (sigma1 + TRUTH[2]) * v
    late = t > 0.1 * t[-1]
    assert np.max(np.abs(got - linear)[late]) < 0.05 * np.max(np.abs(linear))


# ---- the slave station -----------------------------------------------------------------------
def _station(enabled: bool) -> SlaveStation:
    cfg = PRESETS["table1"].model_copy(
        update={"trocar_compensation": TrocarCompensation(enabled=enabled)}
    )
    return SlaveStation(cfg, SD, SD.parameters(), DT, SD.task_position(SLAVE.home_qpos))


@pytest.mark.parametrize("enabled", [True, False])
def test_compensated_force_enters_both_impedance_models_and_braic_keeps_the_sensed(enabled):
    """f_env - f_fric, hand-computed from a given estimate after contact, goes into Eq. (8) (the impedance
    input is -(f_env - f_fric)), to the console (Eq. 9) and into the f_env telemetry; BRAIC
    gets the sensed force. Off: f_fric = 0 everywhere."""
    s = _station(enabled)
    theta = np.array([1.1, 0.4, 2.5])
    if enabled:
        s.trocar_state = s.trocar_state._replace(theta=theta, identifying=False)
    seen: dict = {}
    imp_step, braic_step = s.impedance.step, s.braic.step

    def imp_spy(state, u):
        seen["u"] = np.array(u)
        return imp_step(state, u)

    def braic_spy(state, q, v, ref, f):
        seen["f_braic"] = np.array(f)
        return braic_step(state, q, v, ref, f)

    s.impedance.step, s.braic.step = imp_spy, braic_spy  # type: ignore[method-assign]
    s._ops = None  # the spies sit in the step's unfused rest (the fused one is the same bits:
    # tests/slave_station/test_fused.py); with the identifier on, the step never fuses
    q = np.array(SLAVE.home_qpos) + np.array([0.01, -0.02])
    v = np.array([0.05, -0.02])
    f_sensed = np.array([1.7, -0.1])
    x_m = np.zeros(3)
    master = MasterSample(1, 0.0, OperatingState.ENGAGED, x_m, np.zeros(3), np.zeros(3))
    _, sample, row = s.step(0.001, Reading(0.001, q, v, f_sensed), master)
    v_x = float((s.dyn.jacobian(q) @ v)[0])  # approach axis: world x
    # the LuGre observer from z = 0 over one tick at v_x: z = (g / sigma0)(1 - e^(-sigma0 |v| dt / g)),
    # f_fric = sigma0 z + sigma1 z' + b v with z' = v - sigma0 |v| z / g
    g = theta[0] + theta[1] * math.exp(-((abs(v_x) / 0.01) ** 2))
    z = math.copysign(g / 2e4 * (1.0 - math.exp(-2e4 * abs(v_x) * DT / g)), v_x)
    f_fric = 2e4 * z + 50.0 * (v_x - 2e4 * abs(v_x) * z / g) + theta[2] * v_x
    expected = f_sensed - np.array([f_fric if enabled else 0.0, 0.0])
    np.testing.assert_allclose(seen["u"], -expected, rtol=1e-12)
    np.testing.assert_allclose(sample.f_env[:2], expected, rtol=1e-12)
    np.testing.assert_allclose(LAYOUT.get(row[None], "f_env")[0], expected, rtol=1e-12)
    np.testing.assert_allclose(LAYOUT.get(row[None], "f_fric")[0], f_sensed - expected, atol=1e-15)
    np.testing.assert_array_equal(seen["f_braic"], f_sensed)


def test_free_motion_takes_the_whole_axial_force_out():
    """Before the first contact the instrument touches only the trocar: f_env - f_fric is 0
    along the approach axis (x); the y component is left as sensed."""
    s = _station(True)
    q = np.array(SLAVE.home_qpos)
    _, sample, _ = s.step(0.0, Reading(0.0, q, np.array([0.02, 0.0]), np.array([0.8, 0.3])), None)
    np.testing.assert_allclose(sample.f_env[:2], [0.0, 0.3], atol=1e-15)
