"""Real-time runs of the loop nodes: every sample arrives, and each fault is handled, one test per fault.

* A 2 s real-time run (250 Hz, see RATE_HZ) delivers every sample on every topic. Tolerance: the drive may
  skip whole periods when the machine deschedules it for more than a period (each one is counted in its
  skipped_periods); it publishes their samples late, unless the stall was longer than
  nodes.drive.LATE_PUBLISH_MAX periods (unpublished_periods); every sample it published is answered, and the
  reference and the model publish every sample regardless (they catch up). So: reference and model/state
  have all n samples, drive/state has at least n minus the drive's unpublished periods, and at least 80 %
  of n (a bound that only a heavily overloaded machine misses).
* A second publisher on drive/command is detected (ERROR diagnostics, safe state by default); NaN, wrong
  joint name, wrong length and future stamps on drive/command are dropped and counted.
* SIGKILL of the controller: the drive applies 0 V (safe state) within timing.command_timeout.
* A new controller: fresh commands end the safe state.
* A live gain set on the controller applies from one sample on the controller and on the model (core.switch).
* SIGKILL of the model (model_following): u_comp fades out by exp(-dt/FALLBACK_TAU_S) per sample.
* The drive restarted: the controller resets (no stale filter state) and answers the new drive.
* SIGINT at the end of every test: every node still running exits 0 without a traceback.

The fault tests run the model, the controller and the drive (the reference node only publishes the
reference for the recorder; the controller and the model compute it from the core). Every wait is on an
event with a timeout: probe messages, diagnostics or a node's log line. The checks that nothing more
arrives wait for the drive's own later samples, which keep coming at the loop rate.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, next_drive_misses, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_TOPICS
from dc_servo_friction.core.controller import FALLBACK_TAU_S
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe, stamps_ns
from dc_servo_friction.system.process import NodeProcess

DURATION_S = 2.0
#: 250 Hz rather than 1 kHz: the in-test probe (Python, one thread) records seven topics and must
#: keep up with the nodes on a shared machine; the 1 kHz figures are the benchmark's (benchmarks/bench_ros.py).
RATE_HZ = 250.0
DT_NS = round(1e9 / RATE_HZ)
#: Samples of one run.
N = round(DURATION_S * RATE_HZ) + 1
TIMEOUT_S = 0.05
#: Every JointState topic of the loop.
TOPICS = JOINT_TOPICS
PARAMS: dict[str, Any] = {
    "timing.mode": "realtime",
    "timing.wait_subscribers": 1,
    "timing.command_timeout": TIMEOUT_S,
    "reference.duration": DURATION_S,
    "control.rate_hz": RATE_HZ,
    "compensation.mode": "model_following",  # the model is on the loop: its loss is tested too
    # SCHED_FIFO (as root; a warning and ordinary scheduling otherwise): the other processes on the
    # machine must not turn the loop into a skipped-period count.
    "timing.rt_priority": 10,
}
#: Drive samples the probe waits for after an event before it counts what arrived (0.5 s of the loop):
#: whatever a killed node had sent before it died has reached the probe by then.
SETTLE = round(0.5 * RATE_HZ)
#: Further drive samples during which nothing more may arrive (0.3 s of the loop).
QUIET = round(0.3 * RATE_HZ)
#: Drive samples answered before a fault is injected: the loop runs.
RUNNING = 50
WAIT_S = 30.0


def _ks(probe: Probe, msgs: list[JointState], n: int) -> list[int]:
    return sorted({round(s / DT_NS) for s in probe.sample_stamps(msgs) if s < n * DT_NS})


def _k_of(probe: Probe, msg: JointState) -> int:
    """Sample index of a message (from its stamp and the drive's epoch)."""
    return round(probe.sample_stamps([msg])[0] / DT_NS)


def _newest_k(probe: Probe, msgs: list[JointState]) -> int:
    """Sample index of the newest message (-1 before the first)."""
    return _k_of(probe, msgs[-1]) if msgs else -1


@dataclass
class Loop:
    """The node processes of one test, the probe in their domain and what it records (topic -> messages)."""

    cluster: Cluster
    probe: Probe
    rec: dict[str, list[Any]]
    nodes: dict[str, NodeProcess]

    def start(self, exe: str, params: Mapping[str, Any] | None = None) -> NodeProcess:
        """Start one more node with the test parameters (``params`` on top); it replaces its namesake."""
        node = self.cluster.start(exe, {**PARAMS, **(params or {})})
        self.nodes[exe] = node
        return node

    def start_drive(self) -> NodeProcess:
        """Start the drive; it waits for a drive/state reader per running follower and controller, plus the probe."""
        readers = sum(1 for name, p in self.nodes.items() if name != "drive" and p.poll() is None) + 1
        return self.start("drive", {"timing.drive_state_subscribers": readers})

    def wait_running(self, samples: int = RUNNING) -> None:
        """Wait until the controller has answered ``samples`` drive samples and the drive runs on fresh commands."""
        drive = self.nodes["drive"]
        self.probe.wait_for(lambda: len(self.rec["drive/command"]) >= samples, WAIT_S, "the loop to run")
        self.probe.wait_for(
            lambda: "fresh commands" in drive.stderr or "SAFE" not in drive.stderr, 5.0, "normal running"
        )

    def wait_drive_sample(self, k: int, what: str) -> None:
        """Wait until the probe has the drive's sample ``k`` (or a later one)."""
        self.probe.wait_for(lambda: _newest_k(self.probe, self.rec["drive/state"]) >= k, WAIT_S, what)

    def stop_all_exit_0(self, killed: tuple[NodeProcess, ...] = ()) -> None:
        """SIGINT every node still running: each exits 0 and no node wrote a traceback (``killed`` were SIGKILLed)."""
        codes = self.cluster.stop_all()
        for i, p in enumerate(self.cluster.procs):
            if any(p is k for k in killed):
                codes.pop(f"{p.name}#{i}")
        assert all(rc == 0 for rc in codes.values()), codes
        assert no_traceback(*(p.stderr for p in self.cluster.procs))


@contextmanager
def loop_nodes(
    tmp_path: Path, nodes: tuple[str, ...] = ("model", "controller"), params: Mapping[str, Any] | None = None
) -> Iterator[Loop]:
    """The probe, ``nodes`` (``params`` on top of the test's), the drive in a private domain; all stopped on exit."""
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)  # the probe records 7 kHz: it must not starve behind the nodes
    rec = {t: probe.record(t, JointState) for t in TOPICS}
    probe.record("diagnostics", DiagnosticArray)
    loop = Loop(cluster, probe, rec, {})
    try:
        for name in nodes:
            loop.start(name, params)
        loop.start_drive()
        yield loop
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()


def _kill_controller_until_safe(loop: Loop) -> int:
    """SIGKILL the running controller and wait for the drive's safe state; return its sample."""
    drive, probe = loop.nodes["drive"], loop.probe
    safe_before = drive.stderr.count("SAFE STATE")
    loop.nodes["controller"].kill()
    probe.wait_for(lambda: drive.stderr.count("SAFE STATE") > safe_before, 5.0, "the drive's safe state")
    return int(re.findall(r"SAFE STATE at sample (\d+)", drive.stderr)[-1])


def _fallback_k(ctrl: NodeProcess) -> int:
    """Sample of the controller's newest model_following fallback (from its log)."""
    return int(re.findall(r"no model/state for sample (\d+): u_comp fades out", ctrl.stderr)[-1])


def _in_fallback(ctrl: NodeProcess) -> bool:
    """Whether the controller's newest model_following transition (from its log) is into the fallback."""
    log = ctrl.stderr
    return log.rfind("u_comp fades out") > log.rfind("model/state back")


def test_a_realtime_run_delivers_every_sample_on_every_topic(tmp_path: Path) -> None:
    n = N
    with loop_nodes(tmp_path, nodes=("reference", "model", "controller")) as loop:
        probe, rec, ref, drive = loop.probe, loop.rec, loop.nodes["reference"], loop.nodes["drive"]
        probe.wait_for(lambda: ref.proc.poll() is not None, 60.0, "the reference to finish")
        assert ref.proc.returncode == 0, ref.stderr
        probe.wait_for(lambda: len(_ks(probe, rec["model/state"], n)) >= n, WAIT_S, "every model sample")
        probe.wait_for(lambda: len(_ks(probe, rec["reference"], n)) >= n, WAIT_S, "every reference sample")
        # Each topic is reliable and in order: once a sample past the run is in, every sample of the run is.
        for topic in ("drive/state", "drive/friction", "drive/command", "controller/compensation"):
            probe.wait_for(lambda t=topic: _newest_k(probe, rec[t]) >= n, WAIT_S, f"{topic} past sample {n}")
        ks = {t: _ks(probe, rec[t], n) for t in TOPICS}
        assert ks["reference"] == list(range(n))
        assert ks["model/state"] == list(range(n))
        assert ks["model/command"] == list(range(n))
        got = len(ks["drive/state"])
        probe.wait_for(lambda: bool(probe.diagnostics_of("drive")), 5.0, "drive diagnostics")
        last = probe.diagnostics_of("drive")[-1]
        skipped, unpublished = int(last["skipped_periods"]), int(last["unpublished_periods"])
        assert got >= n - unpublished, f"{got} of {n} drive samples, {skipped} skipped, {unpublished} unpublished"
        assert got >= 0.8 * n, f"{got} of {n} drive samples ({skipped} skipped: machine overloaded?)"
        assert ks["drive/friction"] == ks["drive/state"]
        answered = len(ks["drive/command"])
        assert ks["controller/compensation"] == ks["drive/command"]
        # Enough samples for the drive's timing report below (it counts every sample it ran).
        probe.wait_for(lambda: min(len(rec["drive/state"]), len(rec["drive/command"])) > n, WAIT_S, f"{n} samples")
        loop.stop_all_exit_0()
    # Every published sample is answered, but those the controller never took (gap_samples: samples before
    # it began, periods the drive skipped, and samples replaced in its keep-last STATE_DEPTH drive/state).
    gaps = int(loop.nodes["controller"].timing_report()["counters"].get("gap_samples", 0))
    assert answered >= got - 2 - gaps, f"{answered} answers of {got} drive samples, {gaps} not taken"
    rep = drive.timing_report()
    assert rep["samples"] > n
    assert rep["command_latency_s"]["n"] > 0.9 * n
    # CPU per node: the process's CPU time, at most every core for the whole wall time, over its samples.
    for name in ("drive", "controller", "model", "reference"):
        r = loop.nodes[name].timing_report()
        assert 0.0 < r["cpu_s"] <= r["wall_s"] * (os.cpu_count() or 1) + 0.1, (name, r["cpu_s"], r["wall_s"])
        assert r["cpu_us_per_sample"] == pytest.approx(r["cpu_s"] / r["samples"] * 1e6, rel=0.01, abs=0.1), name
    windows = [d for d in probe.diagnostics_of("drive") if d["cpu_us_per_sample"] != "nan"]
    assert windows and all(float(d["cpu_us_per_sample"]) > 0.0 for d in windows), windows[-1:]
    assert all(0.0 < float(d["cpu_cores"]) <= (os.cpu_count() or 1) + 0.05 for d in windows), windows[-1:]


def test_a_second_publisher_and_bad_commands_on_drive_command_are_detected(tmp_path: Path) -> None:
    with loop_nodes(tmp_path) as loop:
        probe, rec = loop.probe, loop.rec
        loop.wait_running()
        pub = probe.publisher("drive/command", JointState)
        probe.wait_for(
            lambda: any(d.get("command_publishers") == "2" for d in probe.diagnostics_of("drive")),
            20.0,
            "the drive to report two publishers on drive/command",
        )
        two = next(d for d in probe.diagnostics_of("drive") if d.get("command_publishers") == "2")
        assert two["_level"] == "2", two

        def bad(effort: list[float], name: str = "motor", ahead_s: float = 0.0) -> JointState:
            m = JointState()
            m.name = [name]
            m.effort = effort
            stamp = stamps_ns(rec["drive/state"][-1:])[0] + round(ahead_s * 1e9)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            return m

        def rejected(key: str = "rejected_messages") -> int:
            return max(int(d.get(key, "0")) for d in probe.diagnostics_of("drive"))

        before = rejected()
        bads = (
            (bad([math.nan]), "non-finite"),
            (bad([math.inf]), "non-finite"),
            (bad([1.0], name="other"), "name"),
            (bad([1.0, 2.0]), "length"),
            (bad([1.0], ahead_s=5), "future"),
        )
        for m, reason in bads:
            # One at a time, offered again until counted: the drive reads only the newest
            # nodes.messages.INPUT_DEPTH commands, so the controller's may replace one unread.
            key = f"drive/command: {reason}"
            want = rejected(key) + 1
            end = time.monotonic() + 20.0
            while rejected(key) < want:
                assert time.monotonic() < end, f"the drive did not count {key}"
                pub.publish(m)
                retry = time.monotonic() + 2.0
                while rejected(key) < want and time.monotonic() < retry:
                    probe.spin_for(0.05)
        probe.wait_for(lambda: rejected() >= before + 5, 20.0, "the drive to count 5 rejected commands")
        last = probe.diagnostics_of("drive")[-1]
        assert last.get("drive/command: non-finite", "0") != "0", last
        assert math.isfinite(float(last["applied_voltage_v"]))
        probe.node.destroy_publisher(pub)
        probe.wait_for(
            lambda: probe.diagnostics_of("drive")[-1].get("command_publishers") == "1", 20.0, "one publisher again"
        )
        loop.stop_all_exit_0()


def test_the_drive_is_safe_within_the_command_timeout_after_the_controller_is_killed(tmp_path: Path) -> None:
    with loop_nodes(tmp_path) as loop:
        probe, rec = loop.probe, loop.rec
        loop.wait_running()
        ctrl = loop.nodes["controller"]
        safe_k = _kill_controller_until_safe(loop)
        loop.wait_drive_sample(safe_k + SETTLE, "the drive's samples after its safe state")
        n_cmd = len(rec["drive/command"])
        loop.wait_drive_sample(safe_k + SETTLE + QUIET, "more of the drive's samples")
        assert len(rec["drive/command"]) == n_cmd, "commands after the controller was killed"
        last_cmd_k = _newest_k(probe, rec["drive/command"])
        # The command answering k-1 is due at tick k; after command_timeout more the drive is safe.
        assert (safe_k - 1 - last_cmd_k) * DT_NS * 1e-9 <= TIMEOUT_S + DT_NS * 1e-9 + 1e-12, (safe_k, last_cmd_k)
        probe.wait_for(
            lambda: probe.diagnostics_of("drive")[-1].get("safe_state") == "true", 20.0, "safe_state in diagnostics"
        )
        assert probe.diagnostics_of("drive")[-1]["applied_voltage_v"] == "0"
        loop.stop_all_exit_0(killed=(ctrl,))


def test_a_new_controller_ends_the_safe_state(tmp_path: Path) -> None:
    with loop_nodes(tmp_path) as loop:
        loop.wait_running()
        ctrl, drive = loop.nodes["controller"], loop.nodes["drive"]
        _kill_controller_until_safe(loop)
        loop.start("controller")
        loop.probe.wait_for(lambda: "fresh commands" in drive.stderr.split("SAFE STATE")[-1], WAIT_S, "fresh commands")
        loop.stop_all_exit_0(killed=(ctrl,))


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("control.Kp_xd", 0.5),  # the gain stays clamped to the margin limit: the guard's cache has it
        ("control.Kp_xd", 0.02),  # a gain below the limit: one whole-loop check (about 0.1 s here)
        ("control.T_F", 0.0015),  # a new loop: a check and a search (about 0.1 s here)
    ],
)
def test_a_live_set_applies_from_one_sample_on_the_controller_and_the_model_and_never_stalls_the_loop(
    tmp_path: Path, key: str, value: float
) -> None:
    """``ros2 param set /controller KEY VALUE``: both switch at the same sample (core.switch), give or take one.

    The change is prepared off the loop (nodes.offloop), so the drive never waits for a command meanwhile:
    before, a check longer than timing.command_timeout (50 ms) put it in its safe state, and a gain set that
    needed no check still cost a deadline or three (the new controller, built in the callback).
    """
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    # The model one sample ahead: the change's sample then lies beyond what it has published.
    with loop_nodes(tmp_path, params={"timing.model_lead": 1}) as loop:
        probe, rec = loop.probe, loop.rec
        loop.wait_running()
        ctrl, model, drive = loop.nodes["controller"], loop.nodes["model"], loop.nodes["drive"]
        client = AsyncParameterClient(probe.node, "controller")
        probe.wait_for(client.services_are_ready, WAIT_S, "the controller's parameter services")
        safe_before = drive.stderr.count("SAFE STATE")
        misses_before = next_drive_misses(probe)
        before = _newest_k(probe, rec["drive/state"])
        future = client.set_parameters([Parameter(key, value=value)])
        probe.wait_for(future.done, 10.0, "the set's reply")
        assert future.result().results[0].successful, future.result().results[0].reason
        switched = re.compile(r"(?:controller rebuilt|gain unchanged, controller state kept) from sample (\d+)")
        followed = re.compile(r"no-load loop with the new values from sample (\d+)")
        probe.wait_for(lambda: bool(switched.search(ctrl.stderr) and followed.search(model.stderr)), 10.0, "both")
        k_ctrl, k_model = int(switched.findall(ctrl.stderr)[-1]), int(followed.findall(model.stderr)[-1])
        print(f"set after drive sample {before}: the controller switched at {k_ctrl}, the model at {k_model}")
        assert k_ctrl > before and abs(k_ctrl - k_model) <= 1, (before, k_ctrl, k_model)
        assert "applies late" not in ctrl.stderr, ctrl.stderr[-2000:]
        # The model published every sample across the change (those it had published ahead, again).
        end = k_model + 10
        probe.wait_for(lambda: _newest_k(probe, rec["model/state"]) >= end, WAIT_S, f"model sample {end}")
        assert set(range(before, end)) <= set(_ks(probe, rec["model/state"], end)), (before, k_model)
        assert drive.stderr.count("SAFE STATE") == safe_before, drive.stderr[-2000:]
        # The drive's deadline misses from the set to past the switch (its counter, to a status after it), for
        # the record: on this shared machine a quiet window of that length has some now and then, so how many
        # a set costs is measured by benchmarks/bench_params.py, per key, against as many quiet windows.
        misses = next_drive_misses(probe) - misses_before
        print(f"drive deadline misses from the set of {key} to past the switch: {misses}")
        loop.stop_all_exit_0()


def test_u_comp_fades_out_without_a_jump_after_the_model_is_killed(tmp_path: Path) -> None:
    with loop_nodes(tmp_path) as loop:
        probe, rec = loop.probe, loop.rec
        loop.wait_running()
        ctrl, model = loop.nodes["controller"], loop.nodes["model"]
        model.kill()
        # By state, not by a new line: under load the controller may already be in the fallback (a late model
        # sample) when the model is killed, and then it logs no new transition.
        probe.wait_for(lambda: _in_fallback(ctrl), 10.0, "the fallback")
        first_k = _fallback_k(ctrl)
        probe.wait_for(
            lambda: _newest_k(probe, rec["controller/compensation"]) >= first_k + SETTLE, WAIT_S, "compensation samples"
        )
        assert "model/state back" not in ctrl.stderr.split("u_comp fades out")[-1], ctrl.stderr[-2000:]
        fallback_k = _fallback_k(ctrl)
        # From the last sample computed with a model sample on: the fade starts from its u_comp.
        after = [m.effort[0] for m in rec["controller/compensation"] if _k_of(probe, m) >= fallback_k - 1]
        fade = math.exp(-DT_NS * 1e-9 / FALLBACK_TAU_S)
        assert after, "no compensation samples after the model was killed"
        # The documented bound: |u_comp| shrinks by exp(-dt/tau) per sample, so no voltage jump.
        assert all(abs(b - a * fade) <= 1e-12 for a, b in itertools.pairwise(after)), after[:5]
        loop.stop_all_exit_0(killed=(model,))


def test_the_controller_resets_when_the_drive_restarts(tmp_path: Path) -> None:
    with loop_nodes(tmp_path) as loop:
        loop.wait_running()
        ctrl = loop.nodes["controller"]
        assert loop.nodes["drive"].stop() == 0
        loop.start_drive()
        loop.probe.wait_for(lambda: "drive restarted" in ctrl.stderr, WAIT_S, "the controller to see the drive restart")
        loop.stop_all_exit_0()
