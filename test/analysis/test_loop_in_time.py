"""The in-time fraction: the drive's tick counters, its last-second window, and what `dc-servo analyze` reports."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dc_servo_friction.analysis.report import loop_statistics
from dc_servo_friction.bag.records import DiagnosticSample
from dc_servo_friction.bag.run_data import RunData
from dc_servo_friction.core.timing import (
    REMEDIES,
    CommandLatch,
    InTimeWindow,
    Verdict,
    in_time_fraction,
    remedies,
    tick_key,
)


def test_in_time_fraction_counts_every_tick_after_sample_0() -> None:
    # Commands answer samples 0..4 in time, then stop: the held one is late for 2 ticks, then the
    # safe state (timeout 2 periods); one blocked tick at the end.
    latch = CommandLatch(1e-3, 2.5e-3)
    counts = {tick_key(v): 0 for v in Verdict}
    for k in range(10):
        if 1 <= k <= 5:
            latch.offer(k - 1, 0.1 * k)
        counts[tick_key(latch.latch(k)[1])] += 1
    counts[tick_key(latch.latch(10, blocked=True)[1])] += 1
    assert counts == {"ticks_start": 1, "ticks_in_time": 5, "ticks_late": 2, "ticks_safe": 2, "ticks_blocked": 1}
    assert in_time_fraction(counts) == 5 / 10
    assert math.isnan(in_time_fraction({"ticks_start": 1}))


def test_the_window_keeps_the_last_n_ticks_and_says_each_level_change_once() -> None:
    w = InTimeWindow(100)
    assert (w.fraction, w.level(), w.changed()) == (1.0, 0, None)
    for _ in range(100):
        w.add(True)
    for _ in range(5):
        w.add(False)
    assert (w.fraction, w.level()) == (0.95, 1)
    assert w.changed() == 1
    assert w.changed() is None
    assert "misses its deadlines" in w.describe()
    assert "lock-step" in w.describe()
    for _ in range(10):
        w.add(False)
    assert (w.fraction, w.level(), w.changed()) == (0.85, 2, 2)
    for _ in range(100):
        w.add(True)  # older ticks leave the window
    assert (w.fraction, w.changed()) == (1.0, 0)
    assert w.describe() == "100.0 % of the last second's periods in time"


def test_a_node_with_real_time_priority_is_not_told_to_take_it() -> None:
    assert remedies(0) == REMEDIES
    assert "composed" in REMEDIES[0]
    assert "priority" in REMEDIES[1]
    assert remedies(20) == (REMEDIES[0], *REMEDIES[2:])
    assert remedies(0, composed=True) == REMEDIES[1:]
    assert remedies(20, composed=True) == REMEDIES[2:]
    assert not any("priority" in r for r in remedies(20))
    w = InTimeWindow(10, remedies(20))
    w.add(False)
    assert "priority" not in w.describe()


def _run(diagnostics: list[DiagnosticSample], timing: str = "realtime") -> RunData:
    n = 5
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    return RunData(
        path=Path("bag"),
        storage="mcap",
        stamp_ns=stamps,
        signals={},
        custom_data={"timing_mode": timing},
        topics={},
        counts={},
        diagnostics=diagnostics,
        clock_ns=np.empty(0, dtype=np.int64),
        receive_ns={"drive/state": stamps + 5, "drive/command": stamps + 300_000},
    )


def _status(name: str, **values: int) -> DiagnosticSample:
    return DiagnosticSample(0, name, 0, "running", {k: str(v) for k, v in values.items()})


def test_analyze_takes_the_in_time_fraction_from_the_drives_last_status() -> None:
    drive = "/axis1/drive"
    run = _run(
        [
            _status(drive, ticks_start=1, ticks_in_time=10, ticks_late=10, skipped_periods=0),
            _status("/axis1/controller", ticks_in_time=0, ticks_late=99),
            _status(drive, ticks_start=1, ticks_in_time=970, ticks_late=20, ticks_safe=10, skipped_periods=3),
        ]
    )
    loop = loop_statistics(run, 1000.0)
    assert loop is not None
    assert loop.in_time_fraction == 970 / 1000
    assert loop.skipped_periods == 3


def test_without_the_drives_diagnostics_the_in_time_fraction_is_unknown() -> None:
    loop = loop_statistics(_run([_status("/controller", ticks_in_time=5)]), 1000.0)
    assert loop is not None
    assert math.isnan(loop.in_time_fraction)
    assert loop.skipped_periods == -1


def test_a_lockstep_bag_takes_the_loops_pace_from_the_drive_not_from_its_simulation_time_log() -> None:
    """Its log times are /clock time: 1 kHz and 0.3 ms latency by construction; the drive measured its own."""
    statuses = [_status("/drive", achieved_rate_hz=r, command_latency_p50_us=u) for r, u in ((2400, 400), (2600, 600))]
    statuses.append(_status("/drive", achieved_rate_hz=2700, command_latency_p50_us=500))
    loop = loop_statistics(_run(statuses, "lockstep"), 1000.0)
    assert loop is not None
    assert loop.achieved_rate_hz == 2600.0
    assert math.isnan(loop.interval_p50_ms)
    assert loop.latency_p50_ms == 0.5 and loop.latency_max_ms == 0.6
    real_time = loop_statistics(_run(statuses), 1000.0)
    assert real_time is not None and real_time.achieved_rate_hz == 1000.0  # from the receive times


def test_analyze_reports_each_nodes_cpu_per_sample_as_the_median_of_its_windows() -> None:
    statuses = [_status("/drive", cpu_us_per_sample=v) for v in (900, 60, 80)]  # the first window: start-up
    statuses += [_status("/controller", cpu_us_per_sample=v) for v in (40, 50)]
    statuses.append(DiagnosticSample(0, "/model", 0, "running", {"cpu_us_per_sample": "nan"}))
    loop = loop_statistics(_run(statuses), 1000.0)
    assert loop is not None
    assert loop.cpu_us_per_sample == {"/controller": 45.0, "/drive": 80.0}
    assert loop.as_dict()["cpu_us_per_sample"] == {"/controller": 45.0, "/drive": 80.0}
