"""Convergence from an initial error (issue 12 part 4b), against bounds derived from the gains.

The plant is each robot's rigid-body dynamics integrated here (Pinocchio ABA, RK4, torque held over
the 1 ms period), independent of the controller code. The model is exact (beta_hat(0) = beta and
H, gamma negligible, so beta_tilde = 0 stays) and there is no disturbance; the robots start at
rest at home while the reference sits 5 mm away (x_imp = home + 5 mm along x, at rest).

Bounds, from the closed loop (17)-(18) with beta_tilde = 0 and d = 0:
  M_x (eps' + eta3 eps) + C_x eps = -mu_hat tanh(s eps)
so with V = 1/2 eps^T M_x eps and Property 2 (M_x' - 2 C_x skew), V' = -eta3 eps^T M_x eps
- mu_hat eps^T tanh(s eps) <= -2 eta3 V: ||eps||_M(t) <= ||eps(0)||_M exp(-eta3 t), hence
  ||eps(t)|| <= sqrt(lambda_max(M_x(0)) / lambda_min) ||eps(0)|| exp(-eta3 t)          (E)
with lambda_min the smallest eigenvalue of M_x along the trajectory. The tracking error follows
from (10) as a linear filter of eps: with z = int x~, z'' + eta1 z' + eta2 z = eps, z(0) = 0,
z'(0) = x~(0); eta2 = eta1^2 / 4 (the presets) makes a double pole at a = eta1 / 2, so
  x~(t) = x~(0) (1 - a t) e^{-a t} + int_0^t g(t - u) eps(u) du,   g(t) = (1 - a t) e^{-a t}
and ||x~(t)|| <= ||x~(0)|| |1 - a t| e^{-a t} + int_0^t |g(t - u)| E(u) du                   (X)
Both bounds hold in continuous time; the loop is sampled at 1 ms (eta3 dt = 0.03-0.06), so the test
allows 10 % on them, and on (E) the Euler integral's error eta2 dt ||x~||. The times to 1 % (eps) and to 0.05 mm (x~) are measured against the times at
which the bounds get there.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from common.braic import Braic
from common.config import PRESETS
from common.dynamics import RobotDynamics
from common.impedance import ImpedanceOutput
from sim.robots import MASTER, SLAVE

OFFSET_M = 0.005
DT, SUBSTEPS, T = 1e-3, 2, 0.6


def _run(spec, role):
    dyn = RobotDynamics.from_mjcf(spec.mjcf, spec.ee_site, spec.task_axes, damping=0.05)
    base = getattr(PRESETS["table1"], role).gains
    gains = base.model_copy(
        update={"adaptation": base.adaptation.model_copy(update={"H": (1e-12,), "gamma": 1e-9})}
    )
    model = pin.buildModelFromMJCF(str(spec.mjcf))
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    data = model.createData()
    ctrl = Braic(dyn, gains, DT, role)
    st = ctrl.initial_state(dyn.parameters())
    q, v = np.array(spec.home_qpos, dtype=float), np.zeros(dyn.n)
    target = dyn.task_position(q)
    target[0] += OFFSET_M
    ref = ImpedanceOutput(x=target, v=np.zeros(dyn.k), a=np.zeros(dyn.k))
    n, h = int(round(T / DT)), DT / SUBSTEPS
    eps, err, lam_min, lam_max = (np.empty(n) for _ in range(4))
    for i in range(n):
        st, out = ctrl.step(st, q, v, ref, np.zeros(dyn.k))
        lam = np.linalg.eigvalsh(dyn.cartesian(q, v).M_x)
        eps[i], err[i], lam_min[i], lam_max[i] = (
            np.linalg.norm(out.eps), np.linalg.norm(out.x_tilde), lam[0], lam[-1],
        )  # fmt: skip
        tau = out.tau

        def acc(qq, vv, tau=tau):
            return pin.aba(model, data, qq, vv, tau)

        for _ in range(SUBSTEPS):  # RK4
            k1q, k1v = v, acc(q, v)
            k2q, k2v = v + 0.5 * h * k1v, acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
            k3q, k3v = v + 0.5 * h * k2v, acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
            k4q, k4v = v + h * k3v, acc(q + h * k3q, v + h * k3v)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return gains, eps, err, lam_min, lam_max


def _first_below(t, y, level):
    """First time from which y stays below level."""
    above = np.flatnonzero(y >= level)
    return float(t[above[-1] + 1]) if above.size else 0.0


@pytest.mark.parametrize(("role", "spec"), [("master", MASTER), ("slave", SLAVE)])
def test_eps_and_tracking_error_converge_from_a_5_mm_offset_within_the_gains_bounds(role, spec):
    gains, eps, err, lam_min, lam_max = _run(spec, role)
    t = np.arange(eps.size) * DT
    e1, e3 = gains.eta1, gains.eta3
    assert gains.eta2 == pytest.approx(e1**2 / 4)  # the double pole the bound (X) assumes
    assert err[0] == pytest.approx(OFFSET_M, rel=1e-6)
    # at rest: eps(0) = eta1 x~(0) + eta2 x~(0) dt (the integral's first Euler step)
    assert eps[0] == pytest.approx((e1 + gains.eta2 * DT) * OFFSET_M, rel=1e-6)
    E = np.sqrt(lam_max[0] / lam_min.min()) * eps[0] * np.exp(-e3 * t)  # (E)
    # + eta2 dt ||x~||: the integral of (10) is an Euler sum over the period, so the sampled eps
    # carries an error of that order which decays with x~ (at eta1 / 2), not at eta3
    assert np.all(eps <= 1.1 * E + gains.eta2 * DT * err), np.max(eps / E)
    a = e1 / 2
    g = np.abs((1 - a * t) * np.exp(-a * t))
    X = OFFSET_M * g + np.convolve(g, E)[: t.size] * DT  # (X)
    assert np.all(err <= 1.1 * X + 1e-9), np.max(err / X)
    # times: measured against the bounds' (1 % of eps(0); 0.05 mm = 1 % of the offset)
    t_eps, t_eps_bound = _first_below(t, eps, 0.01 * eps[0]), _first_below(t, E, 0.01 * eps[0])
    t_err, t_err_bound = _first_below(t, err, 0.01 * OFFSET_M), _first_below(t, X, 0.01 * OFFSET_M)
    assert t_eps <= t_eps_bound * 1.1 and t_err <= t_err_bound * 1.1
    assert t_err_bound < T  # the run is long enough to see the bound reached
    print(f"{role}: eps to 1 % in {t_eps:.3f} s (bound {t_eps_bound:.3f}), "
          f"x~ to 0.05 mm in {t_err:.3f} s (bound {t_err_bound:.3f})")  # fmt: skip
