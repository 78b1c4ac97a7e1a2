"""The paper's experiments (Sec. 6.1-6.4, DFR) in lockstep simulation: the claims, measured.

Each scenario runs once (module-scoped, 40 s of simulated time each) on the default plant profile
(`lab`, docs/plant.md) and several tests read it.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bht.bench.cli import numerics
from console.station import LAYOUT as CL
from sim.lockstep import run
from sim.metrics import KEYS, eps_rms_window
from sim.scenario import load_config
from slave_station.station import LAYOUT as SL

pytestmark = pytest.mark.slow
SCENARIOS = ("table1", "table2", "slave-sluggish", "master-soft", "dfr")
GOLDEN = json.loads((Path(__file__).parent / "golden" / "metrics.json").read_text())


def _metrics(result):
    return result.metrics(realtime_factor=0.0)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in SCENARIOS:
        r = run(load_config(name))
        out[name] = (r, _metrics(r))
    return out


@pytest.mark.parametrize("name", SCENARIOS)
def test_metrics_are_the_pinned_ones(runs, name):
    """tests/sim/golden/metrics.json holds each scenario's metrics.json (9 digits) on the default
    (lab) profile with the gains of docs/gains.md, regenerated when lab became the default and
    when every product moved to common.ordered's fixed order (the BLAS's order had made them
    differ between machines); the runner must keep giving them (scripts/golden_metrics.py
    regenerates the file when a change is meant to alter the results)."""
    m = dict(runs[name][1])
    m.pop("realtime_factor")
    here, made_on = numerics(), GOLDEN["_made_on"]
    other = {k: (v, here.get(k)) for k, v in made_on.items() if here.get(k) != v}
    hint = (
        f"; this machine differs from the goldens' in {other} (tests/sim/test_reproducible.py "
        "shows whether the BLAS or SIMD path changes the bits here)"
        if other
        else ""
    )
    assert m == GOLDEN[name], f"{name}: metrics differ from tests/sim/golden/metrics.json{hint}"


@pytest.mark.parametrize("name", ["table1", "table2"])
def test_bounds_of_the_paper_hold(runs, name):
    """Sec. 6.1/6.4: tracking < 2 mm; heartbeat filtered at the hand; contact kept; safe force."""
    _, m = runs[name]
    assert m["tracking_error_master_max_mm"] < 2.0
    assert m["tracking_error_slave_max_mm"] < 2.0
    assert m["hf_attenuation_db"] >= 10.0
    assert m["contact_loss_fraction"] <= 0.02
    assert m["f_env_peak_n"] <= 3.0


def test_sluggish_slave_presses_harder(runs):
    """Fig. 9: omega_ns = 2 rad/s cannot comply with the heartbeat."""
    assert runs["slave-sluggish"][1]["f_env_peak_n"] >= 1.5 * runs["table1"][1]["f_env_peak_n"]


def test_soft_master_lets_the_heartbeat_reach_the_hand(runs):
    """Fig. 10: k_m = 1 N/m does not filter k_f f_env,HF."""
    assert (
        runs["master-soft"][1]["hf_attenuation_db"] <= runs["table1"][1]["hf_attenuation_db"] - 6.0
    )


def test_dfr_fails_manual_compensation(runs):
    """Fig. 11 and Sec. 6.3: with direct force reflection the hand feels the heartbeat, and the
    surgeon's manual compensation (moving the hand with the tissue seen, 200 ms late and through a
    ~1 Hz bandwidth) cannot cancel it: the tool presses harder at moments (higher peak)."""
    dfr, t1 = runs["dfr"][1], runs["table1"][1]
    assert dfr["hf_attenuation_db"] <= t1["hf_attenuation_db"] - 10.0
    assert dfr["hf_attenuation_true_db"] <= t1["hf_attenuation_true_db"] - 10.0
    assert dfr["f_env_peak_n"] > t1["f_env_peak_n"]
    assert dfr["tracking_error_master_max_mm"] is None  # DFR has no master reference model


@pytest.mark.slow
def test_dfr_detaches_from_the_tissue_on_the_ideal_plant_only(runs):
    """Sec. 6.3's other half, "detachment from the heart tissue surface": on the ideal plant the
    DFR tool leaves the tissue for more of the hold than the 0.02 BRAIC keeps (table1: 0). On the
    lab plant it does not (0.00 in the hold; README, Results): the claim is not reproduced there,
    and which element of the lab plant keeps the tool on the tissue is not established."""
    ideal = run(load_config("dfr", ["plant.profile=ideal"])).metrics(realtime_factor=0.0)
    assert ideal["contact_loss_fraction"] > 0.02
    assert runs["table1"][1]["contact_loss_fraction"] <= 0.02
    assert runs["dfr"][1]["contact_loss_fraction"] <= 0.02  # the lab plant's, as the README says


@pytest.mark.parametrize("name", SCENARIOS)
def test_sliding_surfaces_converge_and_gains_stay_bounded(runs, name):
    r, m = runs[name]
    # eps settles on the floor of the tanh boundary layer under the disturbance that never stops
    # (M_x eps' + K eps = d_x, K = M_x eta3 + slope mu_hat: tests/common/test_braic.py checks
    # that floor against its closed form, and the convergence from an offset against the gains'
    # bounds). Here: the run ends at that floor, not still falling or growing: the RMS of the
    # last 2 s is within 1.5x of that of the 10 s before (a 2 s window holds less than one period
    # of the slave's 0.4 Hz disturbance, hence the margin). The run starts on the
    # sliding surface (zero initial error, Sec. 6.1), so a fall from the first second measures K's
    # growth, not convergence; that criterion is gone.
    t_end = r.simulated_s
    before_s = eps_rms_window(r.slave, SL, "eps_s", t_end - 12.0, t_end - 2.0)
    print(f"{name}: eps final / before, slave {m['eps_slave_rms_final'] / before_s:.2f}", end="")
    assert m["eps_slave_rms_final"] <= 1.5 * before_s, (m["eps_slave_rms_final"], before_s)
    if name != "dfr":
        before_m = eps_rms_window(r.console, CL, "eps_m", t_end - 12.0, t_end - 2.0)
        print(f", master {m['eps_master_rms_final'] / before_m:.2f}", end="")
        assert m["eps_master_rms_final"] <= 1.5 * before_m, (m["eps_master_rms_final"], before_m)
    print()
    mu = np.concatenate([CL.get(r.console, "mu_m")[:, 0], SL.get(r.slave, "mu_s")[:, 0]])
    # bounded (projection, leakage) and far from its 5 N cap on the nominal plant (max 0.97 N)
    assert np.all(np.isfinite(mu)) and mu.max() <= 2.5
    # control quantities never NaN (latency/age are NaN until a first sample arrives, and the
    # heart-rate estimate while there is none, hr_valid = 0: by design)
    skip = {"latency", "slave_age", "master_age", "hr_est"} | (
        {"x_imp_m"} if name == "dfr" else set()
    )
    for table, layout in ((r.console, CL), (r.slave, SL)):
        for field in layout.names():
            if field not in skip:
                assert np.all(np.isfinite(layout.get(table, field))), field


def test_metrics_have_exactly_the_issue_keys(runs):
    m = runs["table1"][1]
    assert tuple(m) == KEYS
    assert m["scenario"] == "table1" and m["heart_rate_bpm"] == 70.0 and m["duration_s"] == 40.0


def test_plant_contact_force_equals_sensor_and_stage_follows_heart(runs):
    r, _ = runs["table1"]
    contact = r.truth[:, 1]
    sensor = SL.get(r.slave, "f_env")[:, 0]
    # the lab sensor (docs/plant.md) has a residual bias of at most 20 mN drawn once, 3 mN noise,
    # a 1/320 N grid and a 200 Hz filter, and the 0.5 g tip body's inertia lies between; compare
    # over the hold window: the offset within the bias bound, the rest within 10 mN RMS
    t = SL.get(r.slave, "t")[:, 0]
    hw = (t > r.hold_window[0]) & (t < r.hold_window[1])
    diff = sensor[hw] - contact[hw]
    assert abs(diff.mean()) <= r.config.plant.slave.force_sensor.bias_n + 0.005
    assert np.sqrt(np.mean((diff - diff.mean()) ** 2)) < 0.01
    from sim.heart import HeartMotion

    heart = HeartMotion(r.config.heart, np.random.default_rng([r.config.seed, 5]))
    x_ref, _, _ = heart.sample(t)
    assert np.max(np.abs(r.truth[:, 0] - x_ref)) < 1e-5  # 0.01 mm


def test_same_seed_is_byte_identical_and_other_seed_same_conclusions(tmp_path):
    """Two CLI runs with one seed give identical metrics.json except the wall-clock realtime_factor."""
    outs = []
    for i, seed in enumerate((0, 0, 7)):
        d = tmp_path / f"run{i}"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "bht.cli",
                "experiment",
                "table1",
                "--out",
                str(d),
                "--no-plots",
                "--no-rrd",
                "--no-progress",
                "--set",
                "duration_s=30",
                "--set",
                f"seed={seed}",
            ],
            check=True,
            capture_output=True,
            timeout=600,
        )
        text = (d / "metrics.json").read_text()
        outs.append(text)
    strip = [[ln for ln in t.splitlines() if "realtime_factor" not in ln] for t in outs]
    assert strip[0] == strip[1]
    assert strip[0] != strip[2]
    m7 = json.loads(outs[2])
    assert m7["tracking_error_slave_max_mm"] < 2.0 and m7["hf_attenuation_db"] >= 10.0
    assert m7["contact_loss_fraction"] <= 0.02 and m7["f_env_peak_n"] <= 3.0
    assert math.isfinite(json.loads(outs[0])["realtime_factor"])


def test_cli_writes_metrics_figures_and_recording(tmp_path):
    d = tmp_path / "t1"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "bht.cli",
            "experiment",
            "table1",
            "--out",
            str(d),
            "--set",
            "duration_s=8",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert tuple(json.loads((d / "metrics.json").read_text())) == KEYS
    for f in (
        "positions.png",
        "forces.png",
        "sliding_surfaces.png",
        "robust_gains.png",
        "recording.rrd",
    ):
        assert (d / f).stat().st_size > 10000, f
    rerun = Path(sys.executable).parent / "rerun"
    v = subprocess.run(
        [str(rerun), "rrd", "verify", str(d / "recording.rrd")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert v.returncode == 0, v.stderr


@pytest.mark.parametrize(
    "args,expect",
    [
        (["nosuch", "--out", "x"], "unknown scenario 'nosuch'; valid scenarios: table1"),
        (
            ["table1", "--out", "x", "--set", "heart.rate_bmp=80"],
            "unknown key 'heart.rate_bmp'; valid keys",
        ),
        (["table1", "--out", "x", "--set", "heart.rate_bpm=-3"], "heart.rate_bpm"),
        (["table1", "--out", "x", "--set", "teleop.mode=magic"], "teleop.mode"),
        (["table1", "--out", "x", "--set", "tissue.stiffness=nan"], "tissue.stiffness"),
    ],
)
def test_bad_config_is_one_line(args, expect):
    r = subprocess.run(
        [sys.executable, "-m", "bht.cli", "experiment", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], r.stderr


def test_design_file_is_accepted(tmp_path):
    toml = tmp_path / "d.toml"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "bht.cli",
            "tune",
            "--design",
            "--hr-min",
            "60",
            "--hr-max",
            "100",
            "--ks",
            "100",
            "--km",
            "4",
            "--out",
            str(toml),
        ],
        check=True,
        timeout=120,
    )
    cfg = load_config(str(toml), ["duration_s=1"])
    assert cfg.slave.impedance.k == (100.0,)
    assert cfg.master.impedance.m[0] == pytest.approx(4.0 / (2 * math.pi * 60 / 60 / 10) ** 2)


def test_an_override_does_not_leak_into_later_loads():
    """load_config once wrote overrides into the SCENARIOS table itself (a shallow merge), so a
    test that changed a gain changed it for every later load in the same process."""
    before = load_config("table1").model_dump()
    changed = load_config(
        "table1", ["slave.gains.adaptation.gamma=30", "heart.rate_bpm=90", "tissue.stiffness=500"]
    )
    assert changed.heart.rate_bpm == 90 and changed.tissue.stiffness == 500
    assert load_config("table1").model_dump() == before


def test_a_partial_override_of_a_nested_default_keeps_its_other_values():
    """`master.safety.link_timeout_s=0.15` once rebuilt master.safety from SafetyConfig's class
    defaults, silently dropping the master's own limits (tau_max 1 N m, f_max 8.5 N, a 9 cm box)
    for the generic ones; the same for master.plant."""
    base = load_config("table1")
    cfg = load_config(
        "table1", ["master.safety.link_timeout_s=0.15", "master.plant.disturbance=0.004"]
    )
    assert cfg.master.safety == base.master.safety.model_copy(update={"link_timeout_s": 0.15})
    assert cfg.master.plant == base.master.plant.model_copy(update={"disturbance": 0.004})
    assert cfg.master.safety.tau_max == 1.0 and cfg.master.safety.workspace_half == 0.09
