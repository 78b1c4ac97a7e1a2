"""`--device viewer`'s logic without a display: the console's side (sim.viewer) and the window's
(sim.viewer_window, with a stand-in for launch_passive) in one process, joined by the real
shared block (sim.viewer_link). The drag read back from the perturbation against hand-computed
values, the keys, the dead-man, the overlays, the slave's mirror against hand-computed
positions, and the one-line error when there is no display. The viewer itself, in its own
process under Xvfb: tests/distributed/test_viewer.py."""

import contextlib
import io
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from common.errors import DeviceError
from sim import viewer, viewer_window
from sim.scenario import load_config
from sim.viewer_link import ViewerLink

TRANSLATE = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)


class FakeHandle:
    """What sim.viewer_window uses of mujoco.viewer.launch_passive's handle."""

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


class InProcess:
    """The window's process, here: reads the payload as the process would, opens the window
    on a FakeHandle; `frame()` is one of its frames."""

    def __init__(self, name: str, payload: bytes) -> None:
        self.params, model = viewer_window.read_start(io.BytesIO(payload))
        self.link = ViewerLink(name=name)
        launch = lambda m, d, key_callback=None, **kw: FakeHandle(m)  # noqa: E731
        self.window = viewer_window.ViewerWindow(model, self.link, self.params, launch)
        self.handle, self.stdin = self.window.handle, io.BytesIO()
        self.link.set("ready", 1.0)

    def poll(self):
        return None

    def wait(self, timeout=None):
        self.link.close()
        return 0


@pytest.fixture
def device():
    procs = []

    def spawn(name, payload):
        procs.append(InProcess(name, payload))
        return procs[0]

    dev = viewer.make_device("console", load_config("table1", []), spawn=spawn)
    yield dev, procs[0]
    dev.close()


def test_the_drag_is_the_grabbed_points_target_minus_where_it_is(device):
    dev, w = device
    v, d, p = dev.viewer, dev.plant.data, w.handle.perturb
    body = dev.plant.model.body("forearm").id  # any link of the master can be grabbed
    w.window.frame()
    assert v.grab() is None  # nothing held
    local = np.array([0.0, 0.0, -0.1])  # a point on the forearm, in its frame
    point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
    p.select, p.localpos[:], p.refselpos[:] = body, local, point + [0.01, -0.02, 0.005]
    p.active = TRANSLATE
    assert v.grab() is None  # not before the window's next frame has written it
    w.window.frame()
    np.testing.assert_allclose(v.grab(), [0.01, -0.02, 0.005], atol=1e-12)
    p.active = 0
    w.window.frame()
    assert v.grab() is None


def test_a_window_that_stops_drawing_lets_go(device):
    dev, w = device
    w.window._act(["grab", "hand"])
    w.window.frame()
    periods = round(viewer.STALE_S / dev.plant.dt)
    held = [dev.viewer.grab() is not None for _ in range(periods + 2)]  # no frame meanwhile
    assert all(held[:periods]) and not any(held[periods + 1 :])
    w.window.frame()
    assert dev.viewer.grab() is not None


def test_a_block_being_written_is_not_read():
    link = ViewerLink(3)
    try:
        ViewerLink.write(link.up, np.arange(1.0, 9.0))
        np.testing.assert_array_equal(link.perturbation(), np.arange(1.0, 9.0))
        link.up[0] += 1.0  # odd: the writer is in the middle of the block
        link.up[1:] = -1.0
        np.testing.assert_array_equal(link.perturbation(), np.arange(1.0, 9.0))  # the last copy
        out = np.empty(link.up.size)
        assert not ViewerLink.read(link.up, out, tries=5)
    finally:
        link.close()


def test_holding_the_perturbation_is_the_dead_man(device):
    dev, w = device
    assert dev.read().presence is False  # nobody holds the handle yet
    w.window._act(["grab", "hand"])
    w.window.frame()
    dev.write(np.zeros(3))
    assert dev.read().presence is True
    w.window._act(["release"])
    w.window.frame()
    dev.write(np.zeros(3))
    assert dev.read().presence is False


def test_the_keys_send_clutch_engage_reset_and_nothing_else(device):
    dev, w = device
    sent = []
    dev.attach(SimpleNamespace(done=0, station=None), sent.append)
    for key in "7895A":
        w.window._key(ord(key))
    assert sent == []  # the keys reach the station on the control thread's next period
    dev.viewer.grab()
    assert sent == ["clutch", "engage", "reset"]


def test_the_overlays_show_the_state_the_reflected_force_and_the_slave(device):
    dev, w = device
    w.window.frame()
    assert "waiting for the station" in w.handle.texts[-1][0][2]
    table = np.zeros((2, viewer.LAYOUT.width))
    viewer.LAYOUT.get(table, "kf_f_env")[1] = [1.5, 0.0, 0.0]
    viewer.LAYOUT.get(table, "state")[1] = 2  # ENGAGED
    x_s = np.array([0.3536, 0.0, 0.0])
    slave = SimpleNamespace(x=x_s, f_env=np.zeros(3))
    dev.attach(SimpleNamespace(done=2, table=table, station=SimpleNamespace(_last_slave=slave)),
               lambda kind: None)  # fmt: skip
    dev.viewer.grab()
    w.window.frame()
    assert w.handle.texts[-1][0][2].startswith("ENGAGED")
    scn, home = w.handle.user_scn, np.asarray(w.params.home)
    kinds = [int(scn.geoms[i].type) for i in range(scn.ngeom)]
    assert kinds == [int(g) for g in (mujoco.mjtGeom.mjGEOM_ARROW, mujoco.mjtGeom.mjGEOM_SPHERE,
                                      mujoco.mjtGeom.mjGEOM_BOX)]  # fmt: skip
    # the slave at its first sample is drawn at the mirror's origin; the rest surface 35 mm
    # ahead of it in slave scale, 35 / 0.7 = 50 mm in the master's
    np.testing.assert_allclose(scn.geoms[1].pos, home + [0.0, 0.0, -0.08], atol=1e-6)
    assert scn.geoms[2].pos[0] == pytest.approx(home[0] + 0.035 / 0.7 + 0.001, abs=1e-6)  # float32


def test_the_mirror_puts_the_tissue_where_the_tool_has_pushed_it():
    p = viewer_window.Params(dt=1e-3, fps=60.0, home=(0.1, 0.0, 0.2), k_p=0.5, tissue_k=400.0,
                             tissue_offset_m=0.03, tip_r=0.005)  # fmt: skip
    x_s0 = np.array([0.35, 0.0, 0.0])
    x_s = x_s0 + [0.03, 0.01, 0.0]  # the tool 30 mm forward, 10 mm aside
    tool, surface, contact = viewer_window.slave_mirror(x_s, 4.0, x_s0, p)
    # hand-computed: 4 N into 400 N/m is 10 mm deep, so the surface is at x_s + 5 mm - 10 mm,
    # 25 mm ahead of x_s0: 50 mm in the master's scene
    assert contact and surface == pytest.approx(0.1 + 0.025 / 0.5)
    np.testing.assert_allclose(tool, [0.1 + 0.06, 0.02, 0.2 - 0.08])
    _, rest, contact = viewer_window.slave_mirror(x_s, 0.0, x_s0, p)
    assert not contact and rest == pytest.approx(0.1 + 0.03 / 0.5)


def test_no_display_is_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(DeviceError) as e:
        viewer.make_device("console", load_config("table1", []))
    assert "needs a display" in str(e.value) and "\n" not in str(e.value)
