"""The session key file (bht.keys) and the stations' refusal to run unauthenticated."""

import argparse
import os
import stat

import pytest

from bht import cli
from bht.keys import (
    KeyFileError,
    read_key_file,
    read_operator_keys,
    read_public_keys,
    write_key_file,
    write_operator_key_file,
    write_public_key_file,
)
from bht.stations import wire_keys
from common import auth
from common.errors import BhtError


def test_a_written_key_is_0600_random_and_never_overwritten(tmp_path):
    a = write_key_file(tmp_path / "a.key")
    assert stat.S_IMODE(a.stat().st_mode) == 0o600
    ka = read_key_file(a)
    assert len(ka) == auth.KEY_SIZE
    with pytest.raises(KeyFileError, match="refusing to overwrite"):
        write_key_file(a)
    assert read_key_file(a) == ka
    write_key_file(a, force=True)
    assert read_key_file(a) != ka  # a new random key
    assert read_key_file(write_key_file(tmp_path / "b.key")) != read_key_file(a)


@pytest.mark.parametrize(
    ("text", "mode", "words"),
    [
        ("ab" * 32, 0o644, "mode 0644 lets others read it; it must be 0600"),
        ("ab" * 32, 0o640, "mode 0640"),
        ("ab" * 31, 0o600, "at least 64 hex digits"),
        ("not hex at all", 0o600, "at least 64 hex digits"),
    ],
)
def test_a_bad_key_file_is_refused_in_one_line(tmp_path, text, mode, words):
    p = tmp_path / "k"
    p.write_text(text + "\n")
    os.chmod(p, mode)
    with pytest.raises(KeyFileError, match=words):
        read_key_file(p)
    with pytest.raises(KeyFileError, match="cannot read"):
        read_key_file(tmp_path / "missing")


def _args(**kw) -> argparse.Namespace:
    return argparse.Namespace(**{"key_file": None, "insecure": False, "session": "or1", **kw})


def test_keys_per_role_and_session(tmp_path):
    k = write_key_file(tmp_path / "s.key")
    m = b"a message body"
    *c, sign_c = wire_keys("console", _args(key_file=k))
    *s, sign_s = wire_keys("slave", _args(key_file=k))
    own_c, peer_c, op_c = (x.tag(m) for x in c)
    own_s, peer_s, op_s = (x.tag(m) for x in s)
    assert own_c == peer_s and own_s == peer_c and own_c != own_s
    # each station's operator commands have a key of their own: no sample key tags a command
    assert len({own_c, own_s, op_c, op_s}) == 4
    assert wire_keys("console", _args(key_file=k, session="or2"))[0].tag(m) != own_c
    # each station signs its states with a key pair of its own; the public keys in stations.pub
    pubs = read_public_keys(write_public_key_file(tmp_path / "stations.pub", read_key_file(k)))
    assert (pubs["console"], pubs["slave"]) == (sign_c.public, sign_s.public)
    assert sign_c.public != sign_s.public
    assert auth.Verifier(pubs["console"], "or1", "console").verify(m, sign_c.sign(m))
    assert not auth.Verifier(pubs["slave"], "or1", "slave").verify(m, sign_c.sign(m))


def test_the_operator_key_file_holds_no_station_key_and_works_like_the_session_key(tmp_path):
    """operator.key: 0600, the operator root and the public keys; read_operator_keys gives the
    same keys from it as from the session key, and a station refuses it as its --key-file."""
    k = write_key_file(tmp_path / "s.key")
    sk = read_key_file(k)
    op = write_operator_key_file(tmp_path / "operator.key", sk)
    assert stat.S_IMODE(op.stat().st_mode) == 0o600
    assert read_operator_keys(op) == read_operator_keys(k)
    text = op.read_text()
    for role in ("console", "slave"):  # no station's HMAC key, nor the session key, is in it
        assert auth.sender_key(sk, "or1", role).hex() not in text
    assert sk.hex() not in text
    with pytest.raises(KeyFileError, match="an operator key file"):
        wire_keys("console", _args(key_file=op))
    bad = tmp_path / "bad.key"
    bad.write_text(text.replace("slave.pub", "slave.pubx"))
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="unexpected line"):
        read_operator_keys(bad)


def test_without_a_key_the_station_refuses_unless_insecure(tmp_path, capsys):
    assert cli.main(["console", "--duration", "0.1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no --key-file: refusing to run unauthenticated" in err[0], err
    assert not (tmp_path / "o").exists()  # refused before anything was written
    assert wire_keys("slave", _args(insecure=True)) == (None, None, None, None)
    err = capsys.readouterr().err
    assert "WARNING: --insecure: wire messages are NOT authenticated" in err
    k = write_key_file(tmp_path / "s.key")
    with pytest.raises(BhtError, match="exclude each other"):
        wire_keys("slave", _args(insecure=True, key_file=k))
