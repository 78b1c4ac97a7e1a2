"""Simulated surgeon: force loop on a toy plant, stability margins, bandwidth, tremor, script."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.optimize import brentq

from common.errors import ConfigError
from sim.heart import HeartConfig, HeartMotion
from sim.surgeon import (
    CREEP_ARM_S,
    PHASES,
    SESSION_PHASES,
    ButterworthLowPass,
    Surgeon,
    SurgeonConfig,
    Tremor,
    min_jerk,
)

DT = 1e-3
WALL_X = 0.04  # m, toy wall position along the approach axis (+x)
WALL_K = 300.0  # N/m (FACTS: default tissue stiffness)


@dataclass
class Run:
    surgeon: Surgeon
    t: np.ndarray  # (n,)
    felt: np.ndarray  # (n,) f_felt given to the surgeon [N]
    phase: list[str]
    intent: np.ndarray  # (n, 3)
    pos: np.ndarray  # (n, 3)


def toy_run(
    cfg: SurgeonConfig,
    duration_s: float,
    wall_motion: Callable[[float], float] | None = None,
    disturbance: Callable[[float], float] | None = None,
    seed: int = 1,
) -> Run:
    """A 3-D point handle (hand + stylus, 0.6 kg, 2 N·s/m drag) that can touch a unilateral
    300 N/m wall normal to x, integrated here (semi-implicit Euler at 1 kHz). The felt force is
    the wall's force on the handle; `disturbance` [N] is added to the felt scalar."""
    mass, drag = 0.6, 2.0
    x, v = np.zeros(3), np.zeros(3)
    s = Surgeon(cfg, np.random.default_rng(seed), DT, x.copy())
    n = int(round(duration_s / DT))
    t_arr = np.arange(n) * DT
    felt = np.zeros(n)
    intent = np.zeros((n, 3))
    pos = np.zeros((n, 3))
    phase: list[str] = []
    for i, t in enumerate(t_arr):
        wall = WALL_X + (wall_motion(t) if wall_motion else 0.0)
        pen = x[0] - wall
        f_wall = np.array([-WALL_K * pen if pen > 0.0 else 0.0, 0.0, 0.0])
        f_hand_felt = f_wall.copy()  # the handle transmits the wall force to the hand
        if disturbance is not None:
            f_hand_felt[0] -= disturbance(t)
        f_muscle = s.step(float(t), x, v, f_hand_felt)
        v = v + (f_muscle + f_wall - drag * v) / mass * DT
        x = x + v * DT
        felt[i] = -f_hand_felt[0]
        intent[i] = s.intent
        pos[i] = x
        phase.append(s.phase)
    return Run(s, t_arr, felt, phase, intent, pos)


@pytest.fixture(scope="module")
def default_run() -> Run:
    return toy_run(SurgeonConfig(), 40.0)


def _window(run: Run, t0: float, t1: float) -> slice:
    return slice(int(round(t0 / DT)), int(round(t1 / DT)))


# -- task script ----------------------------------------------------------------------------
def test_phase_sequence_in_order(default_run: Run) -> None:
    seq = [p for i, p in enumerate(default_run.phase) if i == 0 or p != default_run.phase[i - 1]]
    assert tuple(seq) == PHASES
    cfg = default_run.surgeon.config
    window = default_run.surgeon.hold_window
    assert window is not None
    assert window[1] - window[0] == pytest.approx(cfg.hold_s)
    i_hold = default_run.phase.index("hold")
    assert default_run.t[i_hold] == pytest.approx(window[0])
    assert default_run.phase[-1] == "done"
    i_contact = default_run.phase.index("contact")
    # Contact is declared when the perceived force (0.2 s delayed, 1 Hz filtered), rebuilt here
    # from the felt force, first rises by the threshold over its value when sensing is armed
    # (1 s after the approach move).
    perceived = _perceived(default_run, cfg)
    i_arm = int(round((cfg.start_delay_s + cfg.approach_s + CREEP_ARM_S) / DT))
    rise = perceived[i_arm:] - perceived[i_arm]
    expected = i_arm + int(np.argmax(rise > cfg.contact_threshold_n))
    assert abs(i_contact - expected) <= 2


def test_approach_moves_x_and_y(default_run: Run) -> None:
    i_contact = default_run.phase.index("contact")
    moved = default_run.pos[i_contact] - default_run.pos[0]
    assert moved[0] > 0.03 and moved[1] > 0.003  # both axes show motion (Fig. 5)
    # Free space: the surgeon feels nothing before the wall is touched, and contact is declared
    # only after the touch (never in free space).
    first_touch = int(np.argmax(default_run.felt > 0.0))
    assert first_touch > 0 and np.all(default_run.felt[:first_touch] == 0.0)
    assert i_contact > first_touch


def test_free_motion_feel_is_not_mistaken_for_contact() -> None:
    """A device that pushes back steadily in free space (a rendered spring) does not trigger
    contact: the threshold is on the rise over the feel when sensing is armed."""
    cfg = SurgeonConfig(contact_timeout_s=12.0)
    s = Surgeon(cfg, np.random.default_rng(0), DT, np.zeros(3))
    x, v = np.zeros(3), np.zeros(3)
    for i in range(int(11.0 / DT)):
        felt = np.array([-4.0 * x[0] - 0.4, 0.0, 0.0])  # 0.4 N bias + 4 N/m spring, as a master
        f = s.step(i * DT, x, v, felt)
        v = v + (f + felt - 2.0 * v) / 0.6 * DT
        x = x + v * DT
    assert s.phase == "approach"


def _perceived(run: Run, cfg: SurgeonConfig) -> np.ndarray:
    n_delay = int(round(cfg.reaction_delay_s / DT))
    lpf = ButterworthLowPass(cfg.bandwidth_hz, DT)
    delayed = np.concatenate([np.zeros(n_delay), run.felt])[: run.felt.size]
    return np.array([lpf.update(float(f)) for f in delayed])


def test_retract_leaves_tissue(default_run: Run) -> None:
    cfg = default_run.surgeon.config
    i_done = default_run.phase.index("done")
    assert default_run.felt[i_done:].max() == 0.0
    i_ret = default_run.phase.index("retract")
    back = default_run.intent[i_ret, 0] - default_run.intent[i_done + 1000, 0]
    assert back == pytest.approx(cfg.retract_distance_m, abs=5 * cfg.tremor_rms_m)


def test_hold_starts_when_force_is_steady(default_run: Run) -> None:
    cfg = default_run.surgeon.config
    i_contact = default_run.phase.index("contact")
    i_hold = default_run.phase.index("hold")
    assert (i_hold - i_contact) * DT >= cfg.settle_s - DT
    # Independent check of the gate: mean of the (delayed, filtered) perception over the last
    # second, rebuilt here from the felt force with the same delay and a fresh filter.
    n_delay = int(round(cfg.reaction_delay_s / DT))
    lpf = ButterworthLowPass(cfg.bandwidth_hz, DT)
    delayed = np.concatenate([np.zeros(n_delay), default_run.felt])[: default_run.felt.size]
    perceived = np.array([lpf.update(float(f)) for f in delayed[: i_hold + 1]])
    mean = perceived[i_hold + 1 - int(cfg.settle_window_s / DT) :].mean()
    assert abs(mean - cfg.target_felt_force_n) <= cfg.settle_band_fraction * cfg.target_felt_force_n


def test_hold_starts_at_settle_max_if_never_steady() -> None:
    cfg = SurgeonConfig(settle_band_fraction=1e-9, settle_max_s=5.0, hold_s=2.0)
    run = toy_run(cfg, 12.0)
    i_contact, i_hold = run.phase.index("contact"), run.phase.index("hold")
    assert (i_hold - i_contact) * DT == pytest.approx(cfg.settle_max_s, abs=1.5 * DT)


def test_hold_window_unknown_before_hold() -> None:
    s = Surgeon(SurgeonConfig(), np.random.default_rng(0), DT, np.zeros(3))
    assert s.hold_window is None and s.phase == "approach"


def test_contact_timeout_retracts_without_hold() -> None:
    cfg = SurgeonConfig(approach_distance_m=0.01, contact_timeout_s=8.0)  # wall out of reach
    run = toy_run(cfg, 12.0)
    seq = [p for i, p in enumerate(run.phase) if i == 0 or p != run.phase[i - 1]]
    assert seq == ["approach", "retract", "done"]
    assert run.surgeon.hold_window is None
    # After the min-jerk it creeps on at creep_speed_m_s.
    i4, i7 = int(4.5 / DT), int(7.5 / DT)
    speed = (run.intent[i7, 0] - run.intent[i4, 0]) / 3.0
    assert speed == pytest.approx(cfg.creep_speed_m_s, rel=0.05)


# -- force regulation -----------------------------------------------------------------------
def test_regulation_converges_on_static_wall(default_run: Run) -> None:
    cfg = default_run.surgeon.config
    t0, t1 = default_run.surgeon.hold_window  # type: ignore[misc]
    felt = default_run.felt[_window(default_run, t0, t1)]
    target = cfg.target_felt_force_n
    assert np.all(np.abs(felt - target) < 0.10 * target)
    assert abs(felt[-5000:].mean() - target) < 0.01 * target
    # Quasi-static check: the intent sits k_f/k_eff beyond the wall (hand spring in series).
    k_eff = cfg.hand_stiffness_n_per_m * WALL_K / (cfg.hand_stiffness_n_per_m + WALL_K)
    i = int(round(t1 / DT)) - 1
    assert default_run.intent[i, 0] - WALL_X == pytest.approx(target / k_eff, rel=0.02)


def test_regulation_mean_on_beating_wall() -> None:
    heart = HeartMotion(HeartConfig(), np.random.default_rng(0))
    run = toy_run(SurgeonConfig(), 30.0, wall_motion=heart.position)
    t0, t1 = run.surgeon.hold_window  # type: ignore[misc]
    felt = run.felt[_window(run, t0 + 5.0, t1)]
    target = run.surgeon.config.target_felt_force_n
    assert abs(felt.mean() - target) < 0.10 * target
    assert felt.std() > 0.2  # the raw felt force does oscillate (hand compliance absorbs some)


def _loop_margins(gain: float, k_eff: float, delay: float, bw_hz: float) -> tuple[float, float]:
    """Phase margin [deg] and gain margin [dB] of L(s) = K k B(s) e^{-s tau} / s, B = 2nd-order
    Butterworth (continuous), computed from the closed form of |L| and arg L."""
    wc = 2.0 * math.pi * bw_hz

    def mag(w: float) -> float:
        return gain * k_eff / w * wc**2 / math.sqrt((wc**2 - w**2) ** 2 + 2.0 * (wc * w) ** 2)

    def arg(w: float) -> float:
        return -math.pi / 2 - w * delay - math.atan2(math.sqrt(2.0) * wc * w, wc**2 - w**2)

    w1 = brentq(lambda w: mag(w) - 1.0, 1e-4, 1e3)
    w180 = brentq(lambda w: arg(w) + math.pi, 1e-3, 1e3)
    return 180.0 + math.degrees(arg(w1)), -20.0 * math.log10(mag(w180))


def test_loop_margins_worst_case() -> None:
    cfg = SurgeonConfig()
    args = (cfg.regulation_gain_m_per_ns, cfg.reaction_delay_s, cfg.bandwidth_hz)
    # Worst case for any passive device: k_eff -> k_h (infinitely stiff environment).
    pm, gm = _loop_margins(args[0], cfg.hand_stiffness_n_per_m, *args[1:])
    print(f"\nworst-case (k_eff = k_h) margins: PM = {pm:.1f} deg, GM = {gm:.1f} dB")
    assert pm > 45.0 and gm > 6.0
    pm6, gm6 = _loop_margins(6 * args[0], 93.1, *args[1:])
    assert pm6 < 0.0 and gm6 < 0.0  # the unstable case used below


def test_stable_with_delay_and_unstable_with_six_times_the_gain(default_run: Run) -> None:
    cfg = default_run.surgeon.config
    t0, _ = default_run.surgeon.hold_window  # type: ignore[misc]
    stable = default_run.felt[_window(default_run, t0, t0 + 15.0)]
    fast = toy_run(cfg.model_copy(update={"regulation_gain_m_per_ns": 0.06}), 25.0)
    f0, _ = fast.surgeon.hold_window  # type: ignore[misc]
    unstable = fast.felt[_window(fast, f0, f0 + 15.0)]
    target = cfg.target_felt_force_n
    assert np.std(stable) < 0.01 * target
    assert np.std(unstable) > 0.3 * target  # sustained oscillation (limit cycle at the wall)


def paper_master_run(beating: bool, duration_s: float = 32.0) -> tuple[Surgeon, np.ndarray]:
    """The surgeon on the paper's Table 1 teleoperator, idealised: the master handle follows the
    master impedance model (9) exactly, m_m x'' + c_m x' + k_m x = f_sur - k_f f_env (with the
    welded hand mass added), and the slave follows model (8) about k_p x_m against a 300 N/m
    tissue that may beat. Returns the surgeon and f_felt [N] per step."""
    m_m, c_m, k_m, k_f, k_p = 16.0, 11.2, 4.0, 2.0, 0.7
    m_s, c_s, k_s = 0.04, 2.8, 100.0
    cfg = SurgeonConfig()
    heart = HeartMotion(HeartConfig(), 0) if beating else None
    s = Surgeon(cfg, np.random.default_rng(3), DT, np.zeros(3))
    x, v = np.zeros(3), np.zeros(3)
    xt, vt = 0.0, 0.0  # slave impedance deviation x~_imp_s and its rate
    f_sur = np.zeros(3)
    n = int(round(duration_s / DT))
    felt = np.zeros(n)
    for i in range(n):
        t = i * DT
        wall = 0.03 + (heart.position(t) if heart else 0.0)
        pen = k_p * x[0] + xt - wall
        f_env = WALL_K * pen if pen > 0.0 else 0.0  # slave on tissue, along +x
        vt += (-f_env - c_s * vt - k_s * xt) / m_s * DT
        xt += vt * DT
        f_muscle = s.step(t, x, v, -f_sur)  # the handle pushes on the hand with -f_sur
        a = f_muscle - c_m * v - k_m * x - np.array([k_f * f_env, 0.0, 0.0])
        a /= m_m + cfg.hand_mass_kg
        f_sur = f_muscle - cfg.hand_mass_kg * a
        v = v + a * DT
        x = x + v * DT
        felt[i] = s.felt_n
    return s, felt


@pytest.mark.parametrize("beating", [False, True])
def test_regulation_on_paper_master(beating: bool) -> None:
    s, felt = paper_master_run(beating)
    assert s.hold_window is not None
    t0, t1 = s.hold_window
    hold = felt[int(round(t0 / DT)) : int(round(t1 / DT))]
    target = s.config.target_felt_force_n
    print(
        f"\npaper master (beating={beating}): hold from {t0:.2f} s, felt mean "
        f"{hold.mean():.3f} N, std {hold.std():.3f} N, range [{hold.min():.2f}, {hold.max():.2f}]"
    )
    assert abs(hold.mean() - target) < 0.05 * target
    assert hold.std() < 0.1 * target


def _amplitude(signal: np.ndarray, t: np.ndarray, f_hz: float) -> float:
    """Amplitude of the f_hz component (lock-in over an integer number of periods)."""
    z = 2.0 * np.mean((signal - signal.mean()) * np.exp(-2j * np.pi * f_hz * t))
    return float(abs(z))


@pytest.mark.parametrize("amp_n", [0.3])
def test_heartbeat_disturbance_attenuated_versus_slow(amp_n: float) -> None:
    cfg = SurgeonConfig(hold_s=30.0, tremor_rms_m=0.0)
    response = {}
    for f_hz, n_periods in ((0.1, 2), (1.17, 23)):
        t_start = 12.0  # well into hold (contact ~3 s, hold ~6 s)

        def dist(t: float, f_hz: float = f_hz, t_start: float = t_start) -> float:
            return amp_n * math.sin(2 * math.pi * f_hz * (t - t_start)) if t >= t_start else 0.0

        run = toy_run(cfg, 37.0, disturbance=dist)
        assert run.surgeon.hold_window is not None
        h0, h1 = run.surgeon.hold_window
        t_end = h1 - 0.5
        t_begin = t_end - n_periods / f_hz
        assert h0 < t_start and t_begin > t_start + 3.0  # measured in hold, after the transient
        w = _window(run, t_begin, t_end)
        response[f_hz] = _amplitude(run.intent[w, 0], run.t[w], f_hz) / amp_n
    ratio = response[1.17] / response[0.1]
    print(
        f"\nintent per N of felt disturbance: 0.1 Hz {response[0.1] * 1e3:.2f} mm/N, "
        f"1.17 Hz {response[1.17] * 1e3:.3f} mm/N, ratio {ratio:.3f}"
    )
    assert ratio < 0.2
    # Independent prediction: |C / (1 + C P)| with C = K_i B(jw) e^{-jw tau} / (jw), P = k_eff.
    k_eff = cfg.hand_stiffness_n_per_m * WALL_K / (cfg.hand_stiffness_n_per_m + WALL_K)
    wc = 2 * math.pi * cfg.bandwidth_hz
    for f_hz, measured in response.items():
        jw = 2j * math.pi * f_hz
        c = cfg.regulation_gain_m_per_ns * wc**2 / (jw**2 + math.sqrt(2) * wc * jw + wc**2)
        c *= np.exp(-jw * cfg.reaction_delay_s) / jw
        assert measured == pytest.approx(abs(c / (1 + c * k_eff)), rel=0.15)


# -- building blocks ------------------------------------------------------------------------
def test_butterworth_response() -> None:
    fc, dt = 1.0, DT
    t = np.arange(int(40.0 / dt)) * dt
    for f_hz, expected in ((0.0, 1.0), (fc, 1.0 / math.sqrt(2.0)), (10.0, (fc / 10.0) ** 2)):
        lpf = ButterworthLowPass(fc, dt)
        x = np.cos(2 * np.pi * f_hz * t)
        y = np.array([lpf.update(float(v)) for v in x])
        tail = slice(len(t) // 2, None)
        amp = float(np.mean(y[tail])) if f_hz == 0.0 else _amplitude(y[tail], t[tail], f_hz)
        assert amp == pytest.approx(expected, rel=0.02)


def test_min_jerk_profile() -> None:
    assert min_jerk(0.0) == (0.0, 0.0) and min_jerk(1.0) == (1.0, 0.0)
    assert min_jerk(0.5)[0] == pytest.approx(0.5)
    assert min_jerk(0.5)[1] == pytest.approx(1.875)  # peak speed of min-jerk
    h = 1e-6
    for tau in (0.1, 0.37, 0.8):
        fd = (min_jerk(tau + h)[0] - min_jerk(tau - h)[0]) / (2 * h)
        assert min_jerk(tau)[1] == pytest.approx(fd, rel=1e-8)


def test_tremor_rms_band_and_velocity() -> None:
    cfg = SurgeonConfig()
    tremor = Tremor(cfg, np.random.default_rng(4))
    t = np.arange(int(20.0 / DT)) * DT
    pos = np.array([tremor.offset(float(x))[0] for x in t])  # (n, 3)
    rms = np.sqrt(np.mean(pos**2, axis=0))
    print(f"\ntremor RMS per axis [um]: {np.round(rms * 1e6, 1)}")
    assert np.all(np.abs(rms / cfg.tremor_rms_m - 1.0) < 0.2)
    freqs = np.fft.rfftfreq(t.size, DT)
    power = np.abs(np.fft.rfft(pos * np.hanning(t.size)[:, None], axis=0)) ** 2
    in_band = (freqs >= cfg.tremor_low_hz) & (freqs <= cfg.tremor_high_hz)
    assert np.all(power[in_band].sum(axis=0) / power.sum(axis=0) > 0.999)
    h = 1e-6
    for x in (0.1, 3.3, 17.0):
        fd = (tremor.offset(x + h)[0] - tremor.offset(x - h)[0]) / (2 * h)
        np.testing.assert_allclose(tremor.offset(x)[1], fd, rtol=1e-6, atol=1e-9)


def test_muscle_force_is_hand_impedance_about_intent() -> None:
    cfg = SurgeonConfig()
    s = Surgeon(cfg, np.random.default_rng(2), DT, np.array([0.1, -0.05, 0.02]))
    tremor = Tremor(cfg, np.random.default_rng(2))  # same draws as the surgeon's
    x, v = np.array([0.103, -0.049, 0.018]), np.array([0.01, -0.02, 0.005])
    t = 0.5  # still before start_delay_s: intent = start + tremor
    f = s.step(t, x, v, np.zeros(3))
    tp, tv = tremor.offset(t)
    expected = cfg.hand_stiffness_n_per_m * (np.array([0.1, -0.05, 0.02]) + tp - x)
    expected += cfg.hand_damping_ns_per_m * (tv - v)
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-12)


def test_felt_force_sign_convention() -> None:
    s = Surgeon(
        SurgeonConfig(approach_axis=(0.0, 1.0, 0.0)), np.random.default_rng(0), DT, np.zeros(3)
    )
    s.step(0.0, np.zeros(3), np.zeros(3), np.array([0.0, -1.5, 0.0]))  # device pushes back
    assert s.felt_n == pytest.approx(1.5)


def test_same_seed_same_forces() -> None:
    a = toy_run(SurgeonConfig(), 5.0, seed=9)
    b = toy_run(SurgeonConfig(), 5.0, seed=9)
    c = toy_run(SurgeonConfig(), 5.0, seed=10)
    assert np.array_equal(a.intent, b.intent)
    assert not np.array_equal(a.intent, c.intent)


# -- config ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("hand_stiffness_n_per_m", -1.0),
        ("hand_damping_ns_per_m", -0.1),
        ("reaction_delay_s", 2.0),
        ("bandwidth_hz", 0.0),
        ("tremor_rms_m", -1e-6),
        ("tremor_high_hz", 7.0),
        ("approach_axis", (1.0, 1.0, 0.0)),
        ("contact_threshold_n", 3.0),
        ("contact_timeout_s", 2.0),
        ("hold_s", 0.0),
        ("settle_max_s", 1.0),
        ("unknown_field", 1.0),
    ],
)
def test_bad_config_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValidationError, match=field):
        SurgeonConfig(**{field: value})


def test_bad_constructor_arguments() -> None:
    cfg = SurgeonConfig()
    with pytest.raises(ConfigError, match="dt"):
        Surgeon(cfg, np.random.default_rng(0), 0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="start_position"):
        Surgeon(cfg, np.random.default_rng(0), DT, np.zeros(2))
    with pytest.raises(ConfigError, match="tremor_high_hz"):
        Surgeon(SurgeonConfig(tremor_high_hz=60.0), np.random.default_rng(0), 0.01, np.zeros(3))


def test_a_session_repeats_the_task_with_idle_and_a_clutched_reposition() -> None:
    """cycles = 2: approach ... retract, idle for idle_s, reposition (pedal pressed) back to the
    start, then the same task again with its times counted from the new approach; two holds."""
    cfg = SurgeonConfig(cycles=2, hold_s=5.0, idle_s=2.0, reposition_s=3.0, retract_distance_m=0.06)
    run = toy_run(cfg, 75.0)
    seq = [p for i, p in enumerate(run.phase) if i == 0 or p != run.phase[i - 1]]
    assert tuple(seq) == PHASES[:4] + SESSION_PHASES + PHASES
    windows = run.surgeon.hold_windows
    assert len(windows) == 2 and run.surgeon.hold_window == windows[0]
    i_idle, i_rep = run.phase.index("idle"), run.phase.index("reposition")
    assert run.t[i_rep] - run.t[i_idle] == pytest.approx(cfg.idle_s, abs=2 * DT)
    i_app = i_rep + run.phase[i_rep:].index("approach")
    assert run.t[i_app] - run.t[i_rep] == pytest.approx(cfg.reposition_s, abs=2 * DT)
    # the reposition brings the intent back to where the first approach started (tremor aside)
    np.testing.assert_allclose(run.intent[i_app], run.intent[0], atol=5 * cfg.tremor_rms_m)
    # the second contact comes as long after its approach began as the first after t = 0
    i_c1 = run.phase.index("contact")
    i_c2 = i_app + run.phase[i_app:].index("contact")
    assert run.t[i_c2] - run.t[i_app] == pytest.approx(run.t[i_c1], abs=0.05)


def test_probe_strokes_during_the_start_delay() -> None:
    """probe_amplitude_m = A, period T: the intent along the axis is (A/2)(1 - cos(2 pi t / T))
    (tremor off) for the whole periods inside the start delay (two here), then still at the start
    until the approach move begins; A < 0 moves back first."""
    A, T = -0.03, 3.0
    cfg = SurgeonConfig(start_delay_s=7.0, probe_amplitude_m=A, probe_period_s=T, tremor_rms_m=0.0,
                        contact_timeout_s=25.0)  # fmt: skip
    s = Surgeon(cfg, np.random.default_rng(0), DT, np.zeros(3))
    z = np.zeros(3)
    for i in range(int(6.9 / DT)):
        t = i * DT
        s.step(t, z, z, z)
        want = 0.5 * A * (1.0 - math.cos(2 * math.pi * t / T)) if t < 2 * T else 0.0
        assert s.intent[0] == pytest.approx(want, abs=1e-12), t
