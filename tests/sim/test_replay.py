"""Record and replay of the surgeon's input (sim.replay): a recorded run is reproduced exactly.

The oracle is the original run itself: the scripted surgeon closes its loop on what it feels, the
replay applies the recorded forces open loop, and the two runs must agree to the last bit.
"""

import json

import numpy as np
import pytest

from common.errors import ConfigError
from sim.lockstep import run
from sim.replay import FORMAT, ReplaySurgeon, SurgeonInput, load_input, save_input
from sim.scenario import load_config

# 3 s of table1 (lab plant); a short session (clutch pedal) too, to replay the pedal
SHORT = ["duration_s=3.0"]
SESSION = ["duration_s=3.0", "surgeon.cycles=2", "surgeon.approach_s=0.5", "surgeon.start_delay_s=0.1",
           "surgeon.contact_timeout_s=1.0", "surgeon.retract_s=0.3", "surgeon.idle_s=0.1",
           "surgeon.reposition_s=0.5"]  # fmt: skip


def _metrics_bytes(result) -> bytes:
    # realtime_factor is the machine's speed, not the run's: fixed at 0
    return json.dumps(result.metrics(realtime_factor=0.0), sort_keys=True).encode()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One scripted run per case, its recorded input and its result."""
    out = {}
    for name, sets in (("table1", SHORT), ("session", SESSION)):
        path = tmp_path_factory.mktemp("rec") / f"{name}.npz"
        cfg = load_config("table1", sets)
        out[name] = (cfg, path, run(cfg, record_input=path))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", ["table1", "session"])
def test_replaying_a_scripted_surgeons_input_reproduces_its_run(recorded, case):
    cfg, path, original = recorded[case]
    replay_cfg = load_config("table1", [*(SHORT if case == "table1" else SESSION),
                                        f"surgeon.replay={path}"])  # fmt: skip
    replayed = run(replay_cfg)
    assert _metrics_bytes(replayed) == _metrics_bytes(original)
    np.testing.assert_array_equal(replayed.console, original.console)
    np.testing.assert_array_equal(replayed.slave, original.slave)
    assert replayed.hold_windows == original.hold_windows


@pytest.mark.slow
def test_a_replay_twice_gives_byte_identical_metrics(recorded):
    _, path, _ = recorded["table1"]
    cfg = load_config("table1", [*SHORT, f"surgeon.replay={path}"])
    assert _metrics_bytes(run(cfg)) == _metrics_bytes(run(cfg))


def test_the_recording_holds_one_row_per_period_with_the_pedal_of_the_session(recorded):
    cfg, path, original = recorded["session"]
    rec = load_input(path, cfg.dt)
    assert len(rec) == original.ticks == 3000
    assert rec.header["source"] == "hand" and rec.header["format"] == FORMAT
    assert rec.presence.all()
    # the session's surgeon pressed the pedal (reposition) and let it up again
    assert rec.pedal.any() and not rec.pedal[-1] and not rec.pedal[0]
    # the scripted hand pushes along +x (approach) in the first second
    assert rec.force[:1000, 0].max() > 0.0


class _Device:
    hand_present = True


def test_replay_sets_presence_before_each_reading_and_lets_go_at_the_end():
    force = np.arange(9, dtype=float).reshape(3, 3)
    rec = SurgeonInput(force, np.array([True, False, True]), np.array([False, True, False]),
                       {"dt": 0.001, "hold_windows": [[0.5, 1.0]]})  # fmt: skip
    s, dev = ReplaySurgeon(rec), _Device()
    s.bind(dev)
    seen = []
    for _ in range(4):
        present = dev.hand_present  # what reading k reports
        f = s.step(0.0, None, None, None)
        seen.append((present, f.tolist(), s.pedal))
    assert seen == [
        (True, [0.0, 1.0, 2.0], False),
        (False, [3.0, 4.0, 5.0], True),
        (True, [6.0, 7.0, 8.0], False),
        (False, [0.0, 0.0, 0.0], False),  # past the end: no force, no hand
    ]
    assert s.hold_window == (0.5, 1.0)


def _save(path, **change):
    rec = SurgeonInput(np.zeros((4, 3)), np.ones(4, bool), np.zeros(4, bool), {"dt": 0.001})
    save_input(path, rec)
    if change:
        with np.load(path) as z:
            data = {k: z[k] for k in z.files}
        data.update(change)
        np.savez(path, **data)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"header": np.array("{}")}, "header is not a 'bht-surgeon-input' header"),
        ({"header": np.array(json.dumps({"format": FORMAT, "version": 2, "dt": 0.001}))},
         "format version 2; this version reads 1"),
        ({"force": np.zeros((4, 2))}, "force must be finite float64 of shape (N, 3)"),
        ({"force": np.full((4, 3), np.nan)}, "force must be finite"),
        ({"presence": np.ones(3, bool)}, "presence must be bool of shape (4,)"),
    ],
)  # fmt: skip
def test_a_bad_file_is_refused_in_one_line_naming_it(tmp_path, change, message):
    path = tmp_path / "in.npz"
    _save(path, **change)
    with pytest.raises(ConfigError) as e:
        load_input(path, 0.001)
    text = str(e.value)
    assert message in text and str(path) in text and "\n" not in text


def test_a_missing_foreign_or_mistimed_file_is_refused_in_one_line(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a recording")
    good = tmp_path / "in.npz"
    _save(good)
    for path, dt, message in [
        (tmp_path / "none.npz", 0.001, "does not exist"),
        (text, 0.001, "is not a recorded input (.npz)"),
        (good, 0.002, "recorded at dt = 0.001 s, this run has dt = 0.002 s"),
    ]:
        with pytest.raises(ConfigError, match="surgeon input") as e:
            load_input(path, dt)
        assert message in str(e.value) and "\n" not in str(e.value)


def test_a_bad_replay_file_in_the_config_fails_when_the_master_is_built(tmp_path):
    from sim.scenario import master_device

    cfg = load_config("table1", [f"surgeon.replay={tmp_path / 'x.npz'}"])
    with pytest.raises(ConfigError, match="does not exist"):
        master_device(cfg)
