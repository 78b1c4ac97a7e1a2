"""Every `bht` command line in the README's shell blocks is accepted by bht's own parser as
written (issue 34): an option renamed or removed, or a choice that no longer exists, fails here
before a newcomer meets it. The template lines of "Commands" are expanded: each `[...]` group is
taken in, the first of `a|b` alternatives, placeholders (FILE, DIR, S, NAME, ...) replaced by
sample values. Parsing, not running: what the commands do is tested where they are."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from bht.cli import build_parser

README = Path(__file__).resolve().parents[2] / "README.md"
PLACEHOLDERS = {
    "FILE": "x.toml", "DIR": "out/x", "NAME": "table1", "F.npz": "x.npz", "F.rrd": "x.rrd",
    "FILE.json": "x.json", "k=v": "seed=1", "tcp://HOST:8786": "tcp://127.0.0.1:8786",
}  # fmt: skip
NUMBER_AFTER = {"--duration", "--wait"}  # "S" there is seconds, elsewhere a session name


def _lines() -> list[str]:
    text = README.read_text()
    blocks = re.findall(r"^```sh\n(.*?)^```$", text, flags=re.S | re.M)
    out = []
    for block in blocks:
        for line in block.splitlines():
            line = line.split("#", 1)[0].strip()
            if line.startswith("bht "):
                out.append(line)
    return out


def _argvs(line: str) -> list[list[str]]:
    """The concrete argument lists a template line stands for."""
    # inside a group, `[--a X|--b Y]`: the first alternative only
    line = re.sub(r"\[([^\]|]*)\|[^\]]*\]", r"[\1]", line)
    line = line.replace("[", " [ ").replace("]", " ] ")
    variants = []
    for part in re.split(r"\s;\s|\s\|\s(?=bht )", line):
        words = [w for w in shlex.split(part) if w not in ("[", "]", "...", "bht")]
        argv, prev = [], ""
        for w in words:
            w = w.split("|")[0] if "|" in w and not w.startswith("tcp:") else w
            w = w.replace(",...", "")
            if w == "S":
                w = "5" if prev in NUMBER_AFTER else "s1"
            argv.append(PLACEHOLDERS.get(w, w))
            prev = w
        variants.append(argv)
    return [v for v in variants if v]


LINES = _lines()


def test_the_readme_has_the_blocks_this_test_reads():
    assert len(LINES) >= 15 and any(ln.startswith("bht operator") for ln in LINES)


@pytest.mark.parametrize("line", LINES)
def test_each_readme_command_line_parses_as_written(line):
    parser = build_parser()
    for argv in _argvs(line):
        if argv[0] == "slave" and "reset" not in argv and "--device" in argv:
            continue  # the --device options are the console's
        try:
            parser.parse_args(argv)
        except SystemExit as exc:  # argparse's way to refuse
            pytest.fail(f"README line {line!r}: `bht {' '.join(argv)}` refused ({exc.code})")
