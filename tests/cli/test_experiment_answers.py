"""`bht experiment` answers where a newcomer expects one (issue 34): why the hold metrics of a
short run are n/a, and a heart beating outside the band the config was designed for."""

from bht import cli
from bht.experiment import NO_HOLD


def test_a_run_shorter_than_the_hold_says_why_its_hold_metrics_are_na(tmp_path, capsys):
    args = ["experiment", "table1", "--set", "duration_s=0.5", "--no-plots", "--no-rrd",
            "--no-progress", "--out", str(tmp_path)]  # fmt: skip
    assert cli.main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "  heartbeat at the hand: n/a attenuation (hf rms k_f f_env vs f_sur)" in lines
    assert f"  n/a: {NO_HOLD}" in lines


def test_a_heart_rate_outside_the_designed_band_warns_and_one_inside_does_not(tmp_path, capsys):
    base = ["experiment", "table1", "--set", "duration_s=0.05", "--no-plots", "--no-rrd",
            "--no-progress"]  # fmt: skip
    assert cli.main([*base, "--out", str(tmp_path / "a"), "--set", "heart.rate_bpm=150"]) == 0
    err = capsys.readouterr().err
    assert (
        "bht experiment: WARNING: the heart beats at 150 bpm, outside the band the impedances "
        "were designed for (60-100 bpm)"
    ) in err
    assert cli.main([*base, "--out", str(tmp_path / "b")]) == 0  # table1: 70 bpm in 60-100
    assert "WARNING" not in capsys.readouterr().err
