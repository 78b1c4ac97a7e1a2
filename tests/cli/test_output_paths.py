"""Every command checks its output paths before it works, and says in one line what is wrong.

A station writes --out only when its run ends, and an experiment after 40 simulated seconds: an
unwritable path found then would lose the run. These run the commands in-process (`bht.cli.main`)
with a path under a regular file, which no folder can be created in, and with a file where a
folder is wanted (and the reverse). Each case must return with exit code 2 before any work: the
command's Python function calls are counted (sys.setprofile, after a first call has done the
imports), and parsing plus the path checks take about 5 000 calls where building one station
alone takes far more; the folder holds nothing new afterwards.
"""

import sys

import pytest

from bht import cli
from bht.paths import OutputPathError, describe_os_error, output_dir, output_file


@pytest.fixture
def afile(tmp_path):
    f = tmp_path / "afile"
    f.write_text("not a folder\n")
    return f


CASES = [
    # (argv with {f} for a regular file, option named in the error)
    ("experiment table1 --out {f}", "--out"),
    ("experiment table1 --out {f}/sub", "--out"),
    ("demo --duration 1 --out {f}", "--out"),
    ("console --duration 1 --out {f}/sub", "--out"),
    ("slave --duration 1 --save {f}/x.rrd", "--save"),
    ("slave --duration 1 --save {d}", "--save"),
    ("tune --preset table1 --plot {f}/bode.png", "--plot"),
    ("tune --design --hr-min 100 --hr-max 180 --ks 100 --km 4 --out {d}", "--out"),
    ("bench --only dof --quick --out {f}/x.json", "--out"),
    ("certs --out {f}", "--out"),
    ("certs --out {d}/pki --zenoh-configs {f}", "--zenoh-configs"),
]


@pytest.mark.parametrize(("argv", "option"), CASES)
def test_bad_output_path_is_one_line_naming_the_option_before_any_work(
    argv, option, afile, tmp_path, capsys
):
    words = argv.format(f=afile, d=tmp_path).split()
    before = sorted(tmp_path.rglob("*"))
    assert cli.main(words) == 2  # imports, once
    capsys.readouterr()
    calls = _calls(lambda: cli.main(words))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"bht {words[0]}: error: {option} "), err[0]
    assert calls[1] < CALL_BUDGET, (
        f"{calls[1]} calls: the command worked before it checked its output"
    )
    assert calls[0] == 2 and sorted(tmp_path.rglob("*")) == before


CALL_BUDGET = 50_000  # ~10x what parsing and the output checks take


def _calls(fn):
    """(fn's result, the number of Python function calls it made)."""
    n = 0

    def count(frame, event, arg):
        nonlocal n
        n += event == "call"

    sys.setprofile(count)
    try:
        out = fn()
    finally:
        sys.setprofile(None)
    return out, n


def test_certs_creates_nothing_when_one_of_its_folders_is_bad(afile, tmp_path, capsys):
    new = tmp_path / "pki"
    assert cli.main(["certs", "--out", str(new), "--zenoh-configs", str(afile)]) == 2
    assert "--zenoh-configs" in capsys.readouterr().err
    assert not new.exists()


def test_output_dir_creates_parents_and_output_file_accepts_a_new_file(tmp_path):
    d = output_dir(tmp_path / "a" / "b", "--out")
    assert d.is_dir()
    assert output_file(d / "x.json", "--out") == d / "x.json"
    (d / "x.json").write_text("{}")
    assert output_file(d / "x.json", "--out") == d / "x.json"  # overwriting is allowed


def test_messages_name_the_path_and_the_reason(afile, tmp_path):
    with pytest.raises(OutputPathError, match=r"^--out .*afile: exists and is not a folder$"):
        output_dir(afile, "--out")
    with pytest.raises(OutputPathError, match=r"afile is not a folder$"):
        output_file(afile / "x.png", "--plot")
    with pytest.raises(OutputPathError, match=r"folder .*missing does not exist$"):
        output_file(tmp_path / "missing" / "x.png", "--plot")
    with pytest.raises(OutputPathError, match=r"is a folder, not a file$"):
        output_file(tmp_path, "--save")
    try:
        (afile / "x").write_text("")
    except OSError as exc:
        assert describe_os_error(exc) == f"{afile / 'x'}: Not a directory"
