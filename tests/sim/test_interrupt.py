"""Ctrl-C ends a lockstep run early without losing it: the result holds the ticks completed, and
they are the very rows an uninterrupted run with the same seed has."""

import numpy as np
import pytest

from sim import lockstep, parallel
from sim.scenario import load_config

STOP_AT = 1000  # ticks; the progress callback runs every 500


def _interrupt_at(ticks):
    def progress(done, total):
        if done >= ticks:
            raise KeyboardInterrupt  # what Ctrl-C raises in the main thread

    return progress


def _check_prefix(partial, full, at_most):
    assert partial.interrupted and not full.interrupted
    k = partial.ticks
    assert 0 < k <= at_most
    assert partial.slave.shape[0] == partial.truth.shape[0] == k
    for name in ("console", "slave", "truth"):
        assert np.array_equal(getattr(partial, name), getattr(full, name)[:k], equal_nan=True), name
    assert partial.simulated_s == pytest.approx(k * partial.config.dt)
    m = partial.metrics(realtime_factor=0.0)
    assert m["duration_s"] == pytest.approx(k * partial.config.dt)


def test_one_process_run_keeps_the_ticks_done_before_ctrl_c():
    cfg = load_config("table1", ["duration_s=2"])
    full = lockstep.run(cfg)
    partial = lockstep.run(cfg, _interrupt_at(STOP_AT))
    assert partial.ticks == STOP_AT  # raised after tick STOP_AT's rows were written
    _check_prefix(partial, full, STOP_AT)


@pytest.mark.skipif(not parallel.available(), reason="needs x86-64, 2 cores, fork")
def test_two_process_run_keeps_the_ticks_both_sides_did_before_ctrl_c():
    cfg = load_config("table1", ["duration_s=2"])
    full = lockstep.run(cfg)
    partial = parallel.run_parallel(cfg, _interrupt_at(STOP_AT))
    _check_prefix(partial, full, STOP_AT)
