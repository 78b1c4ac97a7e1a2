"""The 10-minute `session` scenario (issue 12 part 3): the task repeated, with idle periods and a
clutched reposition between cycles, on the default (lab) plant with the presets' gains.

One run (module-scoped, 600 s simulated) feeds every test. beta_hat is not in the telemetry; the
runner's `observe` hook samples both stations' BRAIC state every 0.5 s.

Stated rates for "settled": at its final rate an estimate must not reach its bound within an hour
of operation: mu_hat drifts less than mu_max / 3600 s (1.4 mN/s for mu_max = 5 N) over the last
minute, and no beta_hat_j more than its projection box's half-width per hour from one task cycle
to the next (beta_hat moves in each transient of a cycle and comes back; sampled at the same
phase of two cycles, what remains is the drift).
"""

from __future__ import annotations

import numpy as np
import pytest

from common.braic import parameter_scale
from common.messages import OperatingState as S
from console.station import LAYOUT as CL
from sim.lockstep import run
from sim.metrics import CONTACT_N, attenuation_db
from sim.scenario import load_config
from slave_station.station import LAYOUT as SL

pytestmark = pytest.mark.slow
HOUR_S = 3600.0


@pytest.fixture(scope="module")
def session():
    cfg = load_config("session")
    samples, boxes = [], {}

    def observe(done, console, slave):
        if not boxes:  # the projection boxes Braic.initial_state set
            boxes["master"] = console.braic.projection_box
            boxes["slave"] = slave.braic.projection_box
        samples.append(
            (done * cfg.dt, console.ctrl_state.beta_hat.copy(), slave.ctrl_state.beta_hat.copy(),
             console.ctrl_state.mu_hat, slave.ctrl_state.mu_hat)
        )  # fmt: skip

    r = run(cfg, observe=observe)
    return r, samples, boxes


def _complete_holds(r):
    """The (start, end) windows of the holds that ended within the run."""
    return [w for w in r.hold_windows if w[1] <= r.simulated_s]


def test_the_session_runs_ten_minutes_of_repeated_tasks_without_a_fault(session):
    r, _, _ = session
    assert r.simulated_s == pytest.approx(600.0)
    assert not np.any(CL.get(r.console, "state")[:, 0] == S.FAULT)
    assert not np.any(SL.get(r.slave, "state")[:, 0] == S.FAULT)
    holds = _complete_holds(r)
    assert len(holds) >= 8, r.hold_windows  # ~60 s a cycle


def test_every_hold_keeps_the_papers_bounds(session):
    """Tracking < 2 mm (both robots), hf attenuation >= 10 dB, contact loss <= 0.02 and
    f_env <= 3 N, in each complete hold (the Must-show bounds of issue 12, per hold)."""
    r, _, _ = session
    cfg = r.config
    tc, ts = CL.get(r.console, "t")[:, 0], SL.get(r.slave, "t")[:, 0]
    em = np.linalg.norm(CL.get(r.console, "x_m") - CL.get(r.console, "x_imp_m"), axis=1)
    es = np.linalg.norm(SL.get(r.slave, "x_s") - SL.get(r.slave, "x_imp_s"), axis=1)
    f_env, f_sur = SL.get(r.slave, "f_env"), CL.get(r.console, "f_sur")
    f_cut = 0.5 * cfg.heart.rate_bpm / 60.0
    for a, b in _complete_holds(r):
        hc, hs = (tc >= a) & (tc < b), (ts >= a) & (ts < b)
        att = attenuation_db(cfg.scaling.k_f, f_env[hs, 0], f_sur[hc, 0], cfg.dt, f_cut)
        summary = (a, em[hc].max(), es[hs].max(), att, np.linalg.norm(f_env[hs], axis=1).max())
        assert em[hc].max() < 2e-3 and es[hs].max() < 2e-3, summary
        assert att >= 10.0, summary
        assert np.mean(f_env[hs, 0] < CONTACT_N) <= 0.02, summary
        assert np.linalg.norm(f_env[hs], axis=1).max() <= 3.0, summary


def test_the_clutch_moves_the_master_and_holds_the_slave(session):
    """While the surgeon repositions with the pedal pressed, the console is PAUSED, the master
    moves back to where the session started (within 3 mm: the hand's intent returns exactly, the
    handle lags it through the grip and the soft k_m) and the slave stays where it was (1 mm)."""
    r, _, _ = session
    paused = CL.get(r.console, "state")[:, 0] == S.PAUSED
    starts = np.flatnonzero(np.diff(paused.astype(int)) == 1) + 1
    ends = np.flatnonzero(np.diff(paused.astype(int)) == -1) + 1
    assert len(starts) >= 8 and len(ends) >= 8
    x_m, x_s = CL.get(r.console, "x_m"), SL.get(r.slave, "x_s")
    s_state = SL.get(r.slave, "state")[:, 0]
    for i0, i1 in zip(starts, ends, strict=False):
        assert np.linalg.norm(x_m[i1] - x_m[i0]) > 0.01  # it went back more than a centimetre
        assert np.linalg.norm(x_m[i1] - x_m[0]) < 3e-3  # ... to the start
        assert np.max(np.linalg.norm(x_s[i0 + 5 : i1] - x_s[i0 + 5], axis=1)) < 1e-3
        assert np.all(s_state[i0 + 5 : i1] == S.PAUSED)


def _last_minute(samples):
    t = np.array([s[0] for s in samples])
    i0 = int(np.searchsorted(t, t[-1] - 60.0))
    return samples[i0], samples[-1], t[-1] - t[i0]


def test_the_estimates_stay_bounded(session):
    """mu_hat in (0, mu_max] and beta_hat inside its projection box, all run long."""
    r, samples, boxes = session
    for role, k in (("master", 1), ("slave", 2)):
        gains = getattr(r.config, role).gains
        mu = np.array([s[2 + k] for s in samples])
        assert np.all(np.isfinite(mu)) and mu.min() > 0 and mu.max() <= gains.adaptation.mu_max
        beta = np.array([s[k] for s in samples])
        lo, hi = boxes[role]
        assert np.all(np.isfinite(beta))
        assert np.all(beta >= lo - 1e-12) and np.all(beta <= hi + 1e-12), role
        n = beta.shape[1] // 12  # the friction coefficients (last 2 n) are never negative
        assert beta[:, 10 * n :].min() >= 0.0, role


def _drifts(r, samples):
    """Per role: mu_hat at the end, |its change| over the last minute per s [N/s], and the
    largest |change| of a beta_hat component over that minute per s, in its scale s_j [1/s]."""
    first, last, span = _last_minute(samples)
    rates = {}
    for role, k in (("master", 1), ("slave", 2)):
        ad = getattr(r.config, role).gains.adaptation
        b0 = samples[0][k]
        n = b0.size // 12  # joints (one body each): p = 10 n + 2 n
        s = parameter_scale(b0, n, n, ad.length_scale, ad.friction_scale)
        rates[role] = (
            last[2 + k],
            abs(last[2 + k] - first[2 + k]) / span,
            float(np.max(np.abs(last[k] - first[k]) / (span * s))),
        )
    print(f"last minute: mu_hat final, drift [N, N/s], max beta_hat drift [scale/s]: {rates}")
    return rates


def test_mu_hat_settles_its_last_minute_drift_is_below_the_stated_rate(session):
    """mu_hat ends below its cap (not held there by the projection) and drifts, over the last
    minute, by less than mu_max per hour. Measured on the lab plant with the gains of
    docs/gains.md (leakages on (22) and (24)): master 0.10 N drifting 0.013 mN/s, slave 0.73 N,
    0.19 mN/s
    (stated: 1.4 mN/s)."""
    r, samples, _ = session
    for role, (mu, mu_rate, _) in _drifts(r, samples).items():
        ad = getattr(r.config, role).gains.adaptation
        assert mu < ad.mu_max, (role, mu)
        assert mu_rate <= ad.mu_max / HOUR_S, (role, mu_rate)


def _cycle_trend(r, samples, box, k, cycles=5):
    """beta_hat sampled at the same phase of the last `cycles` task cycles (the starts of the last
    complete holds): per component, the slope of a straight line through those samples, as a
    fraction of the component's box half-width per hour (>= 1: at that rate it would cross its
    half-width within an hour). Within a cycle beta_hat moves in every transient and comes back;
    what accumulates from cycle to cycle is the drift, and the fit over several cycles keeps the
    cycle-to-cycle wander (a few 1e-2 of a scale, either sign) from reading as one."""
    t = np.array([s[0] for s in samples])
    starts = [a for a, _ in _complete_holds(r)][-cycles:]
    idx = [int(np.searchsorted(t, x)) for x in starts]
    lo, hi = box
    slope = np.polyfit(t[idx] - t[idx[0]], np.array([samples[i][k] for i in idx]), 1)[0]
    return np.abs(slope) / (0.5 * (hi - lo)) * HOUR_S


def test_beta_hat_settles_its_drift_over_the_last_cycles_is_below_the_stated_rate(session):
    """At the drift of the last five task cycles (about 4.6 min) no component of beta_hat would
    cross its projection box's half-width within an hour (the stated rate, as for mu_hat).
    Measured with the presets' leakage on (22) (docs/gains.md): master 0.29, slave 0.47
    half-widths an hour; without it (adaptation.beta_leakage = 0, a 300 s session) the master's
    distal mass and the slave's inertia estimates drifted 11 and 7.5 half-widths an hour."""
    r, samples, boxes = session
    for role, k in (("master", 1), ("slave", 2)):
        per_hour = _cycle_trend(r, samples, boxes[role], k)
        print(f"{role}: beta_hat half-widths per hour, last five cycles: {per_hour.max():.3g}")
        assert per_hour.max() < 1.0, (role, int(per_hour.argmax()), per_hour.max())
