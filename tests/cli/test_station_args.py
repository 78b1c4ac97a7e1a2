"""Station command-line values outside their range are refused in one line before anything starts."""

import pytest

from bht import cli


@pytest.mark.parametrize("value", ["100", "-1", "x", "1.5"])
def test_rt_priority_outside_0_to_99_is_refused(value, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["console", "--rt-priority", value, "--duration", "0.1"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"bht console: error: argument --rt-priority: must be an integer 0-99 (0: off), "
        f"got {value!r} (see bht console --help)"
    ]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--device", "replay"], "--device replay needs --input FILE (a file from --record-input)"),
        (["--input", "x.npz"], "--input FILE is for --device replay"),
        (["--record-input", "/nonexistent/x.npz"],
         "--record-input /nonexistent/x.npz: folder /nonexistent does not exist"),
    ],
)  # fmt: skip
def test_replay_and_record_arguments_are_checked_before_anything_starts(argv, message, capsys):
    code = cli.main(["console", "--insecure", "--duration", "0.1", *argv])
    assert code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"bht console: error: {message}", err
