"""`bht bench --only viewer`'s arithmetic on injected blocks (the real blocks need a display and
measure this machine): the pooled misses, the ratios against the arm without a viewer, the
verdict, and no verdict when the loop misses over 2 % without a viewer."""

from bht.bench import viewer

WORK_P99 = {None: 400.0, "in-process": 1200.0, "idle": 500.0, "normal": 900.0}  # [µs]


def fake_block(misses_without: int):  # type: ignore[no-untyped-def]
    misses = {None: misses_without, "in-process": 300, "idle": misses_without + 2, "normal": 200}

    def block(priority, ticks):  # type: ignore[no-untyped-def]
        out = {"cycles": ticks, "deadline_misses": misses[priority], "work_p50_us": 100.0,
               "work_p99_us": WORK_P99[priority]}  # fmt: skip
        if priority is not None:
            out["viewer"] = {"viewer_frames": 30 * ticks // 1000}  # 30 frames per s
        return out

    return block


def test_the_ratios_and_the_verdict_against_the_arm_without_a_viewer():
    r = viewer.measure(4000, fake_block(1))  # two blocks of 2000 ticks per arm
    assert r["without"]["miss_fraction"] == 2 / 4000
    assert r["with"]["added_miss_fraction"] == 4 / 4000
    assert r["with"]["work_p99_ratio"] == 500.0 / 400.0
    assert r["in_process"]["work_p99_ratio"] == 3.0
    assert r["with_normal"]["viewer_frames_per_s"] == 30.0
    assert r["judged"] and r["target_met"]  # 0.1 points added, 1.25x
    rows = viewer.table_rows(r)
    assert rows[0][3] == "met" and "1.25× (2.25×; 3.00×)" in rows[2][1]


def test_no_verdict_when_the_machine_misses_without_the_viewer():
    r = viewer.measure(4000, fake_block(50))  # 2.5 % missed without
    assert not r["judged"]
    assert viewer.table_rows(r)[0][3].startswith("not judged: 2.5 % missed")
