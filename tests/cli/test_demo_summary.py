"""`bht demo`'s text summary (bht.demo.format_summary) on a hand-made summary.json: the note a
paused station gets names what tripped its watchdog."""

from bht.demo import format_summary


def _summary(rejected: dict, paused: float, link_losses: int = 1) -> dict:
    station = {"state_fraction": {"ENGAGED": 1.0 - paused, "PAUSED": paused},
               "link_losses": link_losses}  # fmt: skip
    role = {"cycles": 40000, "deadline_misses": 10, "deadline_miss_fraction": 0.00025,
            "link": {"latency_max_us": 13865.2, "rejected": rejected}, "station": station}  # fmt: skip
    return {"console": dict(role, station={"state_fraction": {"ENGAGED": 1.0}}), "slave": role,
            "recording": {"path": "out/demo/recording.rrd", "verified": True}}  # fmt: skip


def test_a_paused_station_is_told_the_late_samples_that_tripped_its_watchdog():
    """The gap's own samples arrive late and are rejected (stale), so the longest accepted age
    (13.9 ms here) is below the 50 ms watchdog; the note says both."""
    note = format_summary(_summary({"stale": 3}, 0.64)).splitlines()[-1]
    assert note.startswith("note: the slave paused after a link gap beyond its watchdog")
    assert "3 sample(s) rejected as stale" in note and "13.87 ms" in note
    assert "waited 64 % of the run" in note and "bht operator" in note


def test_no_note_without_a_link_loss_or_for_the_last_moment_of_a_run():
    assert "note:" not in format_summary(_summary({}, 0.64, link_losses=0))
    assert "note:" not in format_summary(_summary({}, 0.005))  # one station stops first
    note = format_summary(_summary({}, 0.2)).splitlines()[-1]
    assert "rejected as stale" not in note and "waited 20 %" in note


def test_na_metrics_of_a_live_run_say_why():
    """A demo shorter than the hold, and the live run's heart-rate error (no true rate live)."""
    s = dict(_summary({}, 0.0, link_losses=0), tracking_error_slave_max_mm=0.2,
             hf_attenuation_db=None, heart_rate_est_error_bpm=None)  # fmt: skip
    lines = format_summary(s).splitlines()
    assert any(ln.startswith("n/a: the hold metrics") for ln in lines)
    assert any(ln.startswith("n/a: heart_rate_est_error_bpm compare with") for ln in lines)
    full = dict(s, hf_attenuation_db=14.0, heart_rate_est_error_bpm=0.3)
    assert not any(ln.startswith("n/a:") for ln in format_summary(full).splitlines())
