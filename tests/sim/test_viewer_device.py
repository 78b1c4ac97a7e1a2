"""`--device viewer`'s logic without a display (sim.viewer with a stand-in for launch_passive):
the drag read from the perturbation against hand-computed values, the keys, the dead-man, and
the one-line error when there is no display. The viewer itself, under Xvfb:
tests/distributed/test_viewer.py."""

import contextlib
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from common.errors import DeviceError
from sim import viewer
from sim.scenario import load_config

TRANSLATE = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)


class FakeHandle:
    """What sim.viewer uses of mujoco.viewer.launch_passive's handle."""

    def __init__(self, model) -> None:
        self.perturb = mujoco.MjvPerturb()
        self.user_scn = mujoco.MjvScene(model, maxgeom=10)
        self.cam = mujoco.MjvCamera()
        self.opt = mujoco.MjvOption()
        self.texts, self.syncs, self.running = [], 0, True

    def lock(self):
        return contextlib.nullcontext()

    def sync(self):
        self.syncs += 1

    def set_texts(self, texts):
        self.texts.append(texts)

    def is_running(self):
        return self.running

    def close(self):
        self.running = False


@pytest.fixture
def device():
    handles = []

    def launch(model, data, key_callback=None, **kw):
        handles.append(FakeHandle(model))
        handles[-1].key_callback = key_callback
        return handles[-1]

    dev = viewer.make_device("console", load_config("table1", []), launch=launch, fps=200.0)
    yield dev, handles[0]
    dev.close()


def test_the_drag_is_the_grabbed_points_target_minus_where_it_is(device):
    dev, h = device
    v, d = dev.viewer, dev.plant.data
    body = dev.plant.model.body("forearm").id  # any link of the master can be grabbed
    assert v.grab() is None  # nothing held
    local = np.array([0.0, 0.0, -0.1])  # a point on the forearm, in its frame
    point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
    p = h.perturb
    p.select, p.localpos[:], p.refselpos[:] = body, local, point + [0.01, -0.02, 0.005]
    p.active = TRANSLATE
    np.testing.assert_allclose(v.grab(), [0.01, -0.02, 0.005], atol=1e-12)
    p.active = 0
    assert v.grab() is None


def test_holding_the_perturbation_is_the_dead_man(device):
    dev, h = device
    assert dev.read().presence is False  # nobody holds the handle yet
    hand = dev.plant.model.body("hand").id
    p = h.perturb
    p.select, p.refselpos[:], p.active = hand, dev.plant.data.xpos[hand], TRANSLATE
    dev.write(np.zeros(3))
    assert dev.read().presence is True
    p.active = 0
    dev.write(np.zeros(3))
    assert dev.read().presence is False


def test_the_keys_send_clutch_engage_reset_and_nothing_else(device):
    dev, h = device
    sent = []
    dev.attach(SimpleNamespace(done=0, station=SimpleNamespace(home=np.zeros(3))), sent.append)
    for key in "7895A":
        h.key_callback(ord(key))
    assert sent == ["clutch", "engage", "reset"]


def test_the_render_thread_syncs_and_writes_the_overlay_text(device):
    dev, h = device
    for _ in range(200):
        if h.syncs >= 3:
            break
        dev.viewer._stop.wait(0.01)
    assert h.syncs >= 3 and "waiting for the station" in h.texts[-1][0][2]


def test_no_display_is_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(DeviceError) as e:
        viewer.make_device("console", load_config("table1", []))
    assert "needs a display" in str(e.value) and "\n" not in str(e.value)
