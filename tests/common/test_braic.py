"""BRAIC closed loop on the true rigid-body dynamics, integrated here (Pinocchio ABA + RK4).

The plant is independent of the controller code: forward dynamics M(q) q'' = tau - C q' - G - F + d
from Pinocchio's ABA with the TRUE parameters; the controller only sees its estimate beta_hat.
"""

import numpy as np
import pinocchio as pin
import pytest

from common.braic import Braic
from common.config import PRESETS, Adaptation, Gains
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput
from sim.robots import MASTER, SLAVE

ARMS = {"slave2": SLAVE, "master3": MASTER}


def _dyn(spec):
    return RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)


def _ref(x0, t, amp=0.01, w=2.0):
    """Smooth reference: x0 + amp sin(w t) on the first axis, amp/2 (1 - cos) on the second."""
    k = x0.size
    x, v, a = x0.copy(), np.zeros(k), np.zeros(k)
    x[0] += amp * np.sin(w * t)
    v[0] = amp * w * np.cos(w * t)
    a[0] = -amp * w * w * np.sin(w * t)
    x[1] += 0.5 * amp * (1 - np.cos(w * t))
    v[1] = 0.5 * amp * w * np.sin(w * t)
    a[1] = 0.5 * amp * w * w * np.cos(w * t)
    return ImpedanceOutput(x=x, v=v, a=a)


def _simulate(spec, gains, T, dt, substeps, beta_err, dist, seed=0, record_v=False, fv=0.0, fc=0.0):
    dyn = _dyn(spec)
    model = pin.buildModelFromMJCF(str(spec.mjcf))
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    data = model.createData()
    rng = np.random.default_rng(seed)
    beta_true = dyn.parameters(fv=fv, fc=fc)
    beta0 = dyn.with_parameter_error(rng, beta_err) if beta_err > 0 else beta_true.copy()
    ctrl = Braic(dyn, gains, dt, "slave")
    st = ctrl.initial_state(beta0)
    q = np.array(spec.home_qpos, dtype=float)
    v = np.zeros(dyn.n)
    x0 = dyn.task_position(q)
    h = dt / substeps
    n = int(round(T / dt))
    eps_n, err, V, mu, bmax = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    Hinv = 1.0 / np.asarray(
        gains.adaptation.H * dyn.n_params if len(gains.adaptation.H) == 1 else gains.adaptation.H
    )

    def acc(qq, vv, tau, t):
        f = tau - fv * vv - fc * np.tanh(vv / 1e-3) + dist(t)
        return pin.aba(model, data, qq, vv, f)

    for i in range(n):
        t = i * dt
        ref = _ref(x0, t)
        st, out = ctrl.step(st, q, v, ref, np.zeros(dyn.k))
        cd = dyn.cartesian(q, v)
        bt = st.beta_hat - beta_true
        V[i] = 0.5 * (
            out.eps @ cd.M_x @ out.eps + bt @ (Hinv * bt) + st.mu_hat**2 / gains.adaptation.gamma
        )
        eps_n[i], err[i], mu[i] = np.linalg.norm(out.eps), np.linalg.norm(out.x_tilde), st.mu_hat
        bmax[i] = np.max(np.abs(st.beta_hat))
        tau = out.tau
        for s in range(substeps):  # RK4 with torque held over the period
            ts = t + s * h
            k1q, k1v = v, acc(q, v, tau, ts)
            k2q, k2v = v + 0.5 * h * k1v, acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v, tau, ts + h / 2)
            k3q, k3v = v + 0.5 * h * k2v, acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v, tau, ts + h / 2)
            k4q, k4v = v + h * k3v, acc(q + h * k3q, v + h * k3v, tau, ts + h)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return dict(eps=eps_n, err=err, V=V, mu=mu, bmax=bmax, beta0=beta0, beta_true=beta_true)


@pytest.mark.parametrize("beta_err", [0.0, 0.3])
@pytest.mark.parametrize("arm", ARMS)
def test_lyapunov_function_does_not_increase(arm, beta_err):
    """Eq. (26): V of Eq. (19) is non-increasing with sgn and no disturbance, under the pure laws
    (22) and (24), whether beta_hat(0) is exact or 30 % off (the proof holds for any beta_hat(0)).

    sgn is approximated by a steep tanh and mu_hat starts negligible, so the robust term vanishes;
    the control period is short (0.2 ms) so the continuous-time argument applies.
    """
    gains = Gains(
        eta1=20.0,
        eta2=100.0,
        eta3=20.0,
        tanh_slope=1e5,
        adaptation=Adaptation(law="pure", H=(0.05,), gamma=1.0, mu0=1e-9),
    )
    r = _simulate(
        ARMS[arm], gains, T=1.0, dt=2e-4, substeps=2, beta_err=beta_err, dist=lambda t: 0.0
    )
    V = r["V"]
    increase = np.max(np.diff(V))
    assert V[0] > 0
    assert increase <= 1e-6 * V[0] + 1e-12, increase
    assert V[-1] < V[0]


@pytest.mark.slow
@pytest.mark.parametrize("arm", ARMS)
def test_robust_adaptive_tracking_with_30_percent_error_and_disturbance(arm):
    """30 % parameter error + friction + bounded disturbance: eps shrinks, |x - x_imp| < 0.1 mm
    after 5 s, and beta_hat, mu_hat stay bounded over 10 simulated minutes (projection on)."""
    spec = ARMS[arm]
    n = len(spec.joints)
    phases = np.linspace(0, 2, n)
    # plant terms sized to the device (the sim's defaults): the PHANToM-like master is light
    amp, fv, fc = (0.002, 0.002, 0.002) if arm == "master3" else (0.01, 0.01, 0.005)
    dist = lambda t: amp * np.sin(2 * np.pi * 0.3 * t + phases)  # noqa: E731  bounded |d| <= amp
    gains = PRESETS["table1"].master.gains if arm == "master3" else PRESETS["table1"].slave.gains
    r = _simulate(spec, gains, T=600.0, dt=1e-3, substeps=1, beta_err=0.3, dist=dist, fv=fv, fc=fc)
    eps, err, t = r["eps"], r["err"], np.arange(r["eps"].size) * 1e-3
    first = np.sqrt(np.mean(eps[t < 1.0] ** 2))
    late = np.sqrt(np.mean(eps[t > t[-1] - 60.0] ** 2))
    # eps converges to the tanh boundary layer around the bounded disturbance, not to 0
    assert late < first / 1.5, (first, late)
    assert np.max(err[t > 5.0]) < 1e-4
    assert np.all(np.isfinite(r["bmax"])) and np.all(np.isfinite(r["mu"]))
    assert np.max(r["bmax"]) <= 1.5 * np.max(np.abs(r["beta0"])) + 0.05  # the projection box
    assert np.max(r["mu"]) <= gains.adaptation.mu_max
    # mu_hat keeps integrating ||eps||_1 inside the tanh boundary layer (24); the projection bounds it
