"""Impedance models (8)-(9) against the closed-form second-order system."""

import numpy as np
import pytest

from common.config import PRESETS, Impedance
from common.impedance import ImpedanceModel, MasterImpedance, SlaveImpedance

DT = 1e-3
CASES = [  # (m, c, k): Table 1 slave, Table 1 master, Table 2 slave (zeta 0.22), sluggish slave
    (0.04, 2.8, 100.0),
    (16.0, 11.2, 4.0),
    (0.011, 0.467, 100.0),
    (25.0, 70.0, 100.0),
]


def closed_form_step(m, c, k, F, t):
    """Underdamped step response of m x'' + c x' + k x = F from rest (textbook closed form)."""
    wn = np.sqrt(k / m)
    z = c / (2 * np.sqrt(m * k))
    wd = wn * np.sqrt(1 - z * z)
    env = np.exp(-z * wn * t)
    x = F / k * (1 - env * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t)))
    v = F / k * env * (wn / np.sqrt(1 - z * z)) * np.sin(wd * t)
    return x, v


@pytest.mark.parametrize("m,c,k", CASES)
def test_step_response_matches_closed_form(m, c, k):
    mod = ImpedanceModel(Impedance(m=m, c=c, k=k), 1, DT)
    F = 1.5
    s = mod.initial_state(u0=np.array([F]))
    n = 5000
    xs, vs, acc = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        s, o = mod.step(s, np.array([F]))
        xs[i], vs[i], acc[i] = o.x[0], o.v[0], o.a[0]
    t = np.arange(1, n + 1) * DT
    x_ref, v_ref = closed_form_step(m, c, k, F, t)
    assert np.max(np.abs(xs - x_ref)) <= 1e-6 * F / k
    assert np.max(np.abs(vs - v_ref)) <= 1e-6 * np.max(np.abs(v_ref))
    # acceleration is the model's own: m a = F - c v - k x
    np.testing.assert_allclose(m * acc, F - c * v_ref - k * x_ref, atol=1e-6 * F)


@pytest.mark.parametrize("m,c,k", CASES[:3])
@pytest.mark.parametrize("bpm", [70.0, 150.0])
def test_frequency_response_at_heart_rate(m, c, k, bpm):
    """Simulated sinusoidal steady state equals 1/(k - m w^2 + j c w) to 1e-6 relative."""
    w = 2 * np.pi * bpm / 60
    mod = ImpedanceModel(Impedance(m=m, c=c, k=k), 1, DT)
    t = np.arange(0, 120.0, DT)
    u = np.sin(w * t)
    s = mod.initial_state(u0=np.array([0.0]))
    # start the model in its exact sinusoidal steady state so no transient has to decay
    H = 1.0 / (k - m * w * w + 1j * c * w)
    s = type(s)(
        e=np.array([np.imag(H)]),
        e_dot=np.array([w * np.real(H)]),
        u_prev=np.array([np.sin(-w * DT)]),
        u_curr=np.array([0.0]),
    )
    y = np.empty(t.size - 1)
    for i in range(1, t.size):
        s, o = mod.step(s, np.array([u[i]]))
        y[i - 1] = o.x[0]
    tt = t[1:]
    A = np.c_[np.sin(w * tt), np.cos(w * tt)]
    a, b = np.linalg.lstsq(A, y, rcond=None)[0]
    H_sim = a + 1j * b
    assert abs(H_sim / H - 1) < 1e-6
    assert abs(mod.discrete_frequency_response(w)[0, 0] / H - 1) < 1e-6


def test_ramp_is_exact():
    """A piecewise-linear input is reproduced exactly (closed form of the ramp response)."""
    m, c, k = 0.04, 2.8, 100.0
    mod = ImpedanceModel(Impedance(m=m, c=c, k=k), 1, DT)
    r = 3.0  # N/s
    s = mod.initial_state(u0=np.array([0.0]))
    # at rest at t = 0 with the ramp's own history, so the three-sample window sees no kink
    s = type(s)(e=s.e, e_dot=s.e_dot, u_prev=np.array([-r * DT]), u_curr=np.array([0.0]))
    n = 2000
    xs = np.empty(n)
    for i in range(n):
        s, o = mod.step(s, np.array([r * (i + 1) * DT]))
        xs[i] = o.x[0]
    # ramp response = integral of the step response / unit step
    t = np.arange(0, n + 1) * DT
    fine = np.linspace(0, t[-1], 200001)
    step, _ = closed_form_step(m, c, k, 1.0, fine)
    integ = np.concatenate([[0], np.cumsum((step[1:] + step[:-1]) / 2 * np.diff(fine))])
    ref = r * np.interp(t[1:], fine, integ)
    assert np.max(np.abs(xs - ref)) < 1e-8 * np.max(np.abs(ref))


def test_per_axis_parameters_are_independent():
    imp = Impedance(m=(0.04, 1.0), c=(2.8, 20.0), k=(100.0, 400.0))
    mod = ImpedanceModel(imp, 2, DT)
    s = mod.initial_state(u0=np.array([1.0, 1.0]))
    for _ in range(3000):
        s, o = mod.step(s, np.array([1.0, 1.0]))
    np.testing.assert_allclose(o.x, [1 / 100.0, 1 / 400.0], rtol=1e-6)


def test_slave_and_master_signs_follow_eqs_8_and_9():
    p = PRESETS["table1"]
    slave = SlaveImpedance(p.slave.impedance, k_p=0.7, n_axes=2, dt=DT)
    s = slave.initial_state()
    x_m = np.array([0.1, 0.02])
    for _ in range(2000):
        s, o = slave.step(s, np.array([1.0, 0.0]), x_m, np.zeros(2), np.zeros(2))
    # Eq. (8) at rest: k_s (x_imp_s - k_p x_m) = -f_env
    np.testing.assert_allclose(o.x, 0.7 * x_m + np.array([-1.0 / 100.0, 0.0]), atol=1e-9)
    master = MasterImpedance(p.master.impedance, k_f=2.0, n_axes=2, dt=DT)
    s = master.initial_state()
    for _ in range(60000):
        s, o = master.step(s, np.array([3.0, 0.0]), np.array([1.0, 0.0]))
    # Eq. (9) at rest: k_m x_imp_m = f_sur - k_f f_env
    np.testing.assert_allclose(o.x, [(3.0 - 2.0) / 4.0, 0.0], rtol=1e-5, atol=1e-9)
