"""One system per domain: a second `dc-servo run` on the domain of a running one is refused at once.

The first run holds the lock of its domain (dc_servo_friction.domainlock) for its whole run and
completes with a clean bag; the second, on the same ROS_DOMAIN_ID, exits 2 within 10 s with one
line naming the domain, the namespace and the first run's nodes. Without a ROS_DOMAIN_ID a run takes
the first free domain, so it runs beside the first and records a clean run (two `make demo` at once).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from bag_support import mcap_times, storage_file

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.core.schema import SPECS
from dc_servo_friction.domainlock import claim, holder
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env

FIRST_S = 12.0
#: The period of `dc-servo run`'s default 1 kHz [ns].
DT_NS = 1_000_000


def _run_cmd(out: Path, *extra: str) -> list[str]:
    cli = [sys.executable, "-m", "dc_servo_friction.cli.main"]
    return [*cli, "run", "--layout", "processes", "--out", str(out), "--quiet", *extra]


def _one_time_base(bag: Path, timing: str, since_ns: int) -> None:
    """Log times, publish times and stamps of a recorded run share one time base (read with Foxglove's reader).

    Real time: ROS time (the drive's epoch, a whole ms since ``since_ns``; the recorder's clock).
    Lock-step: simulation time (epoch 0; the recorder's clock follows ``/clock``, published every
    ``timing.clock_divider`` samples).
    """
    times = mcap_times(storage_file(bag))
    (epoch,) = times["/drive/epoch"]["stamp"].tolist()
    state = times["/drive/state"]
    k = (state["stamp"] - epoch) / DT_NS
    assert np.array_equal(k, np.round(k)) and k.min() >= 0  # the sample index: (stamp - epoch) / dt
    for topic, t in times.items():
        assert np.array_equal(t["publish"], t["stamp"]), topic  # the sender's stamp
    # Received after the sample was stamped, on the same clock: within the recorder's backlog (a second at
    # most, its queue), never 1.8e9 s apart as wall clock against sample time would be.
    lag = (state["log"] - state["stamp"]) / 1e9
    if timing == "realtime":
        assert epoch % 1_000_000 == 0 and since_ns <= epoch <= time.time_ns(), (epoch, since_ns)
        early = 0.005  # the system clock against the drive's monotonic schedule
    else:
        assert epoch == 0
        early = (int(SPECS["timing.clock_divider"].default) + 2) * DT_NS / 1e9  # /clock lags the samples
    assert lag.min() >= -early and lag.max() < 1.0, (timing, lag.min(), lag.max())


def test_a_second_run_on_the_same_domain_is_refused_and_the_first_completes(tmp_path: Path) -> None:
    domain = fresh_domain()
    since_ns = time.time_ns()
    env = ros_env(domain_id=domain, force_localhost=True)
    first_out = tmp_path / "first"
    first = subprocess.Popen(
        # Real time: it lasts its 12 s of wall time, however fast the second one starts.
        _run_cmd(first_out, "--duration", str(FIRST_S), "--timing", "realtime"),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120.0
        drive_log = first_out / "logs" / "drive.log"
        while not (drive_log.exists() and DRIVE_STARTED in drive_log.read_text(encoding="utf-8")):
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first run's drive did not start"
            time.sleep(0.1)
        assert holder(domain)["pid"] == first.pid
        # The interpreter start and imports alone, on this machine now (seconds under heavy load).
        t0 = time.monotonic()
        subprocess.run([sys.executable, "-c", "import dc_servo_friction.cli.main"], check=True, env=env)
        import_s = time.monotonic() - t0
        started = time.monotonic()
        second = subprocess.run(
            _run_cmd(tmp_path / "second", "--duration", "2"),
            env=env,
            capture_output=True,
            text=True,
            timeout=60.0,
            check=False,
        )
        took = time.monotonic() - started
        # Two `make demo` at once: a run without a chosen domain takes a free one and runs beside the first.
        beside_env = dict(env)
        beside_env.pop("ROS_DOMAIN_ID")
        assert first.poll() is None  # it holds its domain's lock while the other run starts
        beside = subprocess.run(
            _run_cmd(tmp_path / "beside", "--timing", "lockstep", "--duration", "0.3"),
            env=beside_env,
            capture_output=True,
            text=True,
            timeout=120.0,
            check=False,
        )
        _, first_err = first.communicate(timeout=180.0)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1, second.stderr
    assert f"ROS_DOMAIN_ID={domain}, namespace /: another system runs there" in lines[0]
    assert f"pid {first.pid}" in lines[0]
    assert "drive" in lines[0]
    assert "controller" in lines[0]
    assert took < 10.0 + import_s, (took, import_s)  # refused within 10 s of its start-up
    assert not (tmp_path / "second").exists()
    assert beside.returncode == 0, beside.stderr[-3000:]
    beside_run = read_bag(tmp_path / "beside" / "bag")
    n = round(0.3 * 1000) + 1
    assert beside_run.counts["drive/state"] >= n and beside_run.counts["drive/command"] >= n, beside_run.counts
    assert not beside_run.warnings, beside_run.warnings
    _one_time_base(tmp_path / "beside" / "bag", "lockstep", since_ns)
    assert first.returncode == 0, first_err[-3000:]
    run = read_bag(first_out / "bag")
    assert not any("truncated" in w for w in run.warnings), run.warnings
    # Without SCHED_FIFO a loaded machine makes the drive skip periods (and the followers shed samples),
    # and a drive sample the controller could not take within its input depth (nodes.messages.STATE_DEPTH
    # periods) is replaced unanswered; most samples the drive published are answered and recorded.
    assert run.counts["drive/state"] > 0.1 * FIRST_S * 1000, run.counts
    assert run.counts["drive/command"] >= 0.8 * run.counts["drive/state"], run.counts
    _one_time_base(first_out / "bag", "realtime", since_ns)
    assert 0 <= run.signals["t"][0] < 1.0  # the analysis counts time from the epoch (sample 0)


def test_claim_without_a_choice_takes_a_free_domain() -> None:
    a = claim(None, ["drive"])
    try:
        b = claim(None, ["drive"])
        try:
            assert a.domain != b.domain
        finally:
            b.release()
        with pytest.raises(RuntimeError, match=f"ROS_DOMAIN_ID={a.domain}, namespace /: another system"):
            claim(a.domain, ["controller"])
    finally:
        a.release()
    claim(a.domain, ["controller"]).release()  # free again
