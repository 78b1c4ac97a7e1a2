"""`--device viewer` under Xvfb (issue 14 part 1): the viewer opens, a perturbation applied through
the viewer handle's API reaches the force sensor within one control period and moves the slave
over Zenoh, letting go pauses following, the engage and clutch keys work, and a screenshot shows
the arm. tests/distributed/viewer_session.py plays the person; this file checks what it wrote."""

import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from console.station import LAYOUT
from sim.scenario import load_config
from tests.distributed import viewer_session as vs
from tests.distributed.conftest import PY, REPO, free_ports

ENGAGED, PAUSED = 2, 3


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run is not installed (make sysdeps)")
    out = tmp_path_factory.mktemp("viewer")
    port_c, port_s = free_ports(2)
    env = {**os.environ, "LP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    r = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", PY, "-m", "tests.distributed.viewer_session",
         str(out), str(port_c), str(port_s)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    z = np.load(out / "session.npz")
    info = json.loads((out / "events.json").read_text())
    print(
        f"console loop under the viewer: {info['loop']}; viewer: {info['viewer']}; "
        f"ticks from an action sent to its use: {info['latency_ticks']}"
    )
    return z["console"], z["x_s"], z["f_true"], info, out


def test_the_drag_reaches_the_force_sensor_within_one_control_period(session):
    table, _, f_true, info, _ = session
    k = info["events"]["drag"]
    cfg = load_config("table1", vs.LINK)
    s, grip, dt = cfg.surgeon, cfg.plant.grip, cfg.dt
    # the drag's spring force k_h |Δ| accelerates the hand; over one period the grip's force on
    # the stylus rises by c_g a dt + k_g a dt^2 / 2 (hand-computed, the stylus still)
    a = s.hand_stiffness_n_per_m * vs.DRAG[0] / s.hand_mass_kg
    expected = grip.damping * a * dt + grip.stiffness * a * dt**2 / 2
    rise = f_true[k, 0] - f_true[k - 1, 0]  # the plant's f_sur after the period with the drag
    quiet = np.median(np.abs(np.diff(f_true[k - 100 : k, 0])))  # its usual change per period
    assert 0.5 * expected < rise < 2 * expected and rise > 5 * quiet, (rise, expected, quiet)
    f_sur = LAYOUT.get(table, "f_sur")[:, 0]
    noise = f_sur[k - 100 : k].std()
    assert f_sur[k + 3] - f_sur[k - 1] > 5 * noise  # the sensor's reading (200 Hz filter)


def test_the_drag_moves_the_slave_and_letting_go_pauses_it(session):
    table, x_s, _, info, _ = session
    ev = info["events"]
    state = LAYOUT.get(table, "state")[:, 0]
    k_drag, k_rel = ev["drag"], ev["release"]
    assert (state[k_drag:k_rel] == ENGAGED).all()
    moved = x_s[k_rel, 0] - x_s[k_drag, 0]  # the slave tool, from its samples over Zenoh
    assert moved > 2e-3, moved
    assert (state[k_rel + 2 : ev["grab@5000"]] == PAUSED).all()
    held = np.abs(x_s[k_rel + 800, :2] - x_s[k_rel + 2, :2]).max()
    assert held < 0.1 * moved, (held, moved)


def test_the_engage_and_clutch_keys_work(session):
    table, _, _, info, _ = session
    ev, state = info["events"], LAYOUT.get(table, "state")[:, 0]
    assert info["viewer"]["viewer_keys"] == ["engage", "engage", "clutch"]
    for k, before, after in ((ev["engage"], PAUSED, ENGAGED), (ev["engage@5500"], PAUSED, ENGAGED),
                             (ev["clutch"], ENGAGED, PAUSED)):  # fmt: skip
        assert state[k - 1] == before and (state[k + 5 : k + 100] == after).all(), k


def test_the_screenshot_shows_the_arm(session):
    *_, out = session
    shown = np.asarray(Image.open(out / "viewer.png").convert("RGB"), dtype=int)
    hidden = np.asarray(Image.open(out / "viewer_hidden.png").convert("RGB"), dtype=int)
    arm = (np.abs(shown - hidden).max(axis=2) > 30).mean()  # pixels of geom group 0: the arm
    assert shown.std() > 2 and arm > 1e-3, (shown.std(), arm)
