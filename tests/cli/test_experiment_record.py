"""`bht experiment --record-input` is checked before the run, in one line."""

import pytest

from bht import cli


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--record-input", "/nonexistent/in.npz"],
         "--record-input /nonexistent/in.npz: folder /nonexistent does not exist"),
        (["--record-input", "{tmp}/in.npz", "--parallel"],
         "--record-input runs in one process: leave out --parallel"),
    ],
)  # fmt: skip
def test_a_bad_record_input_is_refused_before_the_run(tmp_path, capsys, extra, message):
    extra = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    code = cli.main(
        ["experiment", "table1", "--out", str(tmp_path / "out"), "--no-progress", *extra]
    )
    assert code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"bht experiment: error: {message}"
