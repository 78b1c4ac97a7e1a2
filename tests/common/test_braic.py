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


def _simulate(
    spec,
    gains,
    T,
    dt,
    substeps,
    beta_err,
    dist,
    seed=0,
    record_v=False,
    fv=0.0,
    fc=0.0,
    amp=0.01,
    lyapunov=True,
):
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
        ref = _ref(x0, t, amp)
        st, out = ctrl.step(st, q, v, ref, np.zeros(dyn.k))
        if lyapunov:  # V of Eq. (19); NaN when not asked for
            cd = dyn.cartesian(q, v)
            bt = st.beta_hat - beta_true
            V[i] = 0.5 * (
                out.eps @ cd.M_x @ out.eps
                + bt @ (Hinv * bt)
                + st.mu_hat**2 / gains.adaptation.gamma
            )
        else:
            V[i] = np.nan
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
    """30 % parameter error + friction + bounded disturbance: eps stays inside the adaptation's
    dead-zone, |x - x_imp| below dead_zone / eta1 after 5 s, and beta_hat, mu_hat stay bounded
    over 10 simulated minutes (projection on).

    With the presets' dead-zones sized to the lab plant's encoder noise and the leakage on (24)
    (docs/gains.md), mu_hat does not climb inside the dead-zone, so eps stays on its floor
    d / K with K near its start value instead of falling as K grows (it fell 1.5x and more with
    the earlier dead-zones of 0.2 / 0.5 mm/s and no leakage). Measured, first second -> last
    minute: slave 3.7 -> 3.1 mm/s, master 6.5 -> 12.3 mm/s (the first second covers a third of
    the 0.3 Hz disturbance's period, so the two are not comparable; both under the dead-zone)."""
    spec = ARMS[arm]
    n = len(spec.joints)
    phases = np.linspace(0, 2, n)
    # plant terms sized to the device (the sim's defaults): the PHANToM-like master is light
    amp, fv, fc = (0.002, 0.002, 0.002) if arm == "master3" else (0.01, 0.01, 0.005)
    dist = lambda t: amp * np.sin(2 * np.pi * 0.3 * t + phases)  # noqa: E731  bounded |d| <= amp
    gains = PRESETS["table1"].master.gains if arm == "master3" else PRESETS["table1"].slave.gains
    r = _simulate(
        spec,
        gains,
        T=600.0,
        dt=1e-3,
        substeps=1,
        beta_err=0.3,
        dist=dist,
        fv=fv,
        fc=fc,
        lyapunov=False,
    )
    eps, err, t = r["eps"], r["err"], np.arange(r["eps"].size) * 1e-3
    first = np.sqrt(np.mean(eps[t < 1.0] ** 2))
    late = np.sqrt(np.mean(eps[t > t[-1] - 60.0] ** 2))
    # eps stays in the tanh boundary layer around the bounded disturbance, not at 0
    assert late < gains.adaptation.dead_zone, (first, late)
    # |x~| from an eps held inside the dead-zone: the peak gain of s / (s^2 + eta1 s + eta2) with
    # eta2 = (eta1/2)^2 is 1 / eta1 (master 0.83 mm, slave 0.13 mm; it was 0.1 mm for both with the
    # earlier dead-zones). Measured: master 0.22 mm, slave under 0.1 mm.
    assert np.max(err[t > 5.0]) < gains.adaptation.dead_zone / gains.eta1
    assert np.all(np.isfinite(r["bmax"])) and np.all(np.isfinite(r["mu"]))
    assert np.max(r["bmax"]) <= 1.5 * np.max(np.abs(r["beta0"])) + 0.05  # the projection box
    assert np.max(r["mu"]) <= gains.adaptation.mu_max
    # mu_hat keeps integrating ||eps||_1 inside the tanh boundary layer (24); the projection bounds it


@pytest.mark.parametrize(("fraction", "stable"), [(0.9, True), (1.1, False)])
def test_robust_term_rings_past_the_closed_form_limit_of_the_bare_handle(fraction, stable):
    """Why robust_gain_max exists (docs/gains.md), against a closed form.

    Near eps = 0 the robust term mu_hat tanh(slope eps) is a damper b = slope mu_hat per task
    axis, and the model term adds M_x eta3. Sampled at dt with the torque held, the error along
    an eigenvector of M_x with mass m obeys eps+ = (1 - dt eta3 - dt b / m) eps, which is stable
    only while b < m (2 / dt - eta3). The light direction of the master's bare handle (no hand)
    sets the limit (13.3 g, 26.2 N s/m). Here the paper's fixed slope is kept (no cap), and
    mu_hat is pinned (gamma tiny) at 0.9x and 1.1x of that limit. Below it the loop holds the
    handle (eps RMS 0.02 mm/s); above it eps rings at 4 mm/s, with an amplitude that tanh's
    saturation bounds. A sweep gave 0.02 mm/s at 0.95x and 3.4 mm/s at 1.05x.
    """
    base = PRESETS["table1"].master.gains
    dt = 1e-3
    dyn = _dyn(MASTER)
    m_light = float(np.linalg.eigvalsh(dyn.cartesian(MASTER.home_qpos, np.zeros(dyn.n)).M_x)[0])
    limit = m_light * (2.0 / dt - base.eta3)  # [N s/m]
    assert 0.005 < m_light < 0.05  # the 13 g handle of docs/gains.md, not a heavy arm
    mu = fraction * limit / base.tanh_slope
    gains = base.model_copy(
        update={
            "robust_gain_max": None,
            "adaptation": base.adaptation.model_copy(update={"gamma": 1e-9, "mu0": mu}),
        }
    )
    dist = lambda t: 1e-4 * np.sin(2 * np.pi * 0.7 * t + np.arange(dyn.n))  # noqa: E731
    r = _simulate(MASTER, gains, T=1.0, dt=dt, substeps=2, beta_err=0.0, dist=dist, amp=0.0)
    late = r["eps"][500:]  # |eps| over the last 0.5 s [m/s]
    rms = float(np.sqrt(np.mean(late**2)))
    if stable:
        assert rms < 2e-4, rms  # held: a fraction of a mm/s
        assert np.max(r["err"][500:]) < 1e-4
    else:
        assert rms > 2e-3, rms  # rings at several mm/s: tanh's saturation bounds it


@pytest.mark.parametrize("b", [4.0, 8.0, 22.0])
def test_eps_floor_under_a_persistent_disturbance_is_d_over_k(b):
    """The floor of eps in tanh's boundary layer, against a closed form (docs/gains.md).

    With the model exact and a joint disturbance d_q(t) = A sin(w t + phi_j) that never stops,
    the loop on the sliding surface is M_x eps' + (M_x eta3 + b) eps = J^-T d_q, with b = slope
    mu_hat the robust term's gain near eps = 0. In steady state that is the phasor
    eps = (M_x eta3 + b I + i w M_x)^-1 J^-T A e^{i phi}. eps does not go to 0, and its RMS
    falls only as 1/K when K grows: the fall of eps over a run is K_final / K_initial, however
    long it runs. Both adaptations are pinned (H, gamma tiny), so nothing else moves K or learns
    the disturbance.
    """
    base = PRESETS["table1"].master.gains
    dt, mu, A, w = 1e-3, 0.2, 0.005, 2 * np.pi * 0.7
    gains = base.model_copy(
        update={
            "robust_gain_max": None,
            "tanh_slope": b / mu,  # slope mu_hat = b; slope |eps| < 0.15: tanh is linear here
            "adaptation": base.adaptation.model_copy(
                update={"gamma": 1e-9, "mu0": mu, "H": (1e-9,)}
            ),
        }
    )
    dyn = _dyn(MASTER)
    phi = np.arange(dyn.n, dtype=float)
    periods = 4
    T = 1.0 + periods / 0.7
    r = _simulate(
        MASTER, gains, T=T, dt=dt, substeps=2, beta_err=0.0,
        dist=lambda t: A * np.sin(w * t + phi), amp=0.0,
    )  # fmt: skip
    steady = r["eps"][int(round(1.0 / dt)) :]  # after 1 s, whole periods of d [m/s]
    cd = dyn.cartesian(MASTER.home_qpos, np.zeros(dyn.n))
    K = cd.M_x * base.eta3 + b * np.eye(dyn.k)
    eps_hat = np.linalg.solve(K + 1j * w * cd.M_x, np.linalg.solve(cd.J.T, A * np.exp(1j * phi)))
    predicted = np.sqrt(0.5 * np.sum(np.abs(eps_hat) ** 2))
    measured = np.sqrt(np.mean(steady**2))
    assert measured == pytest.approx(predicted, rel=0.02), (measured, predicted)


def test_leakage_settles_mu_hat_at_its_closed_form_and_zero_leakage_is_the_paper_law():
    """With a constant eps the Euler law mu[k+1] = mu[k] + dt (gamma s - sigma (mu[k] - mu0)),
    s = ||eps||_1, has the solution mu_inf + (mu0 - mu_inf)(1 - dt sigma)^k with
    mu_inf = mu0 + gamma s / sigma; inside the dead-zone it decays as (1 - dt sigma)^k to mu0."""
    dyn, dt = _dyn(SLAVE), 1e-3
    gamma, sigma, mu0 = 10.0, 0.5, 0.05
    eps = [0.004, -0.002]  # above the 0.5 mm/s dead-zone
    Y, Jinv = np.zeros((dyn.n, dyn.n_params)), np.eye(2)
    for leakage in (sigma, 0.0):
        ad = Adaptation(gamma=gamma, mu0=mu0, dead_zone=5e-4, leakage=leakage, mu_max=50.0)
        ctrl = Braic(dyn, Gains(adaptation=ad), dt, "slave")
        st = ctrl.initial_state(dyn.parameters())
        for _ in range(3000):
            st = ctrl._adapt(st, [0.0, 0.0], eps, Y, Jinv)
        s = sum(abs(e) for e in eps)
        if leakage:
            mu_inf = mu0 + gamma * s / sigma
            assert st.mu_hat == pytest.approx(mu_inf + (mu0 - mu_inf) * (1 - dt * sigma) ** 3000)
            mu_k = st.mu_hat
            for _ in range(1000):
                st = ctrl._adapt(st, [0.0, 0.0], [1e-4, 0.0], Y, Jinv)  # inside the dead-zone
            assert st.mu_hat == pytest.approx(mu0 + (mu_k - mu0) * (1 - dt * sigma) ** 1000)
        else:
            assert st.mu_hat == pytest.approx(mu0 + 3000 * dt * gamma * s)  # (24), unbounded
