"""`bht console --device viewer` exits cleanly, every time (issue 14: one run in four used to die
with SIGSEGV on the way out while the viewer's GL threads lived in the console's process). Four
runs under Xvfb, three to the end of their duration and one stopped by SIGINT once the window
draws (Ctrl+C in a terminal: the window's process is in a group of its own): each console exits with 0 (130 after SIGINT, as
every station does), its window's process with 0 (sim.viewer says so on stderr otherwise), its
results are written, and no process of the run is left."""

import json
import os
import shutil
import signal
import subprocess
import time

import psutil
import pytest

from sim.viewer_link import ViewerLink
from tests.distributed.conftest import PY, REPO, free_ports

pytestmark = pytest.mark.slow
RUNS = ("duration", "duration", "SIGINT", "duration")


def _console(out, port: int) -> subprocess.Popen:
    env = {**os.environ, "LP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        ["xvfb-run", "-a", "-s", "-screen 0 1024x768x24", PY, "-m", "bht.cli", "console",
         "--device", "viewer", "--insecure", "--quiet", "--wait-peer", "0", "--duration", "2",
         "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--out", str(out)],
        cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip


def _the_console(proc: subprocess.Popen, timeout_s: float = 60.0):  # type: ignore[no-untyped-def]
    """The console's Python process under xvfb-run and its window's, once the window draws."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for p in psutil.Process(proc.pid).children(recursive=True):
            try:
                window = [c for c in p.children() if "sim.viewer_window" in c.cmdline()]
                if "bht.cli" in p.cmdline() and window and _frames(window[0]) > 0:
                    return p, window[0]
            except (psutil.NoSuchProcess, FileNotFoundError):
                pass
        time.sleep(0.05)
    raise AssertionError("the viewer console did not open its window")


def _frames(window: psutil.Process) -> int:
    link = ViewerLink(name=window.cmdline()[-1])  # the block named on its command line
    link.untrack()  # the console removes it
    try:
        return int(link.get("frames"))
    finally:
        link.close()


@pytest.mark.parametrize("k, how", list(enumerate(RUNS)))
def test_the_viewer_console_exits_with_0(tmp_path, k, how):
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run is not installed (make sysdeps)")
    out = tmp_path / f"run{k}"
    proc = _console(out, free_ports(1)[0])
    console, window = _the_console(proc)
    tree = [console, *console.children(recursive=True)]
    if how == "SIGINT":
        console.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    expected = 128 + signal.SIGINT if how == "SIGINT" else 0
    assert proc.returncode == expected, (proc.returncode, err[-2000:])  # xvfb-run passes it on
    assert "window's process exited" not in err, err[-2000:]
    result = json.loads((out / "console.json").read_text())
    assert result["device"]["name"] == "viewer" and result["device"]["viewer_frames"] > 0
    assert result["stopped_by"] == ("SIGINT" if how == "SIGINT" else "duration")
    _, left = psutil.wait_procs(tree, timeout=5)  # the resource tracker follows the console out
    assert not left, [p.cmdline() for p in left]
