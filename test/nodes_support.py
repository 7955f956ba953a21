"""Helpers of the node tests: spawn node processes, stop them with SIGINT, and probe topics.

Every test run uses its own ROS domain (:func:`fresh_domain`) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the in-test probe uses its own rclpy Context on that
domain. Waits are explicit, with timeouts (:meth:`Probe.wait_for`), never bare sleeps.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dc_servo_friction.cli.run import STOP_ORDER
from dc_servo_friction.contract import timing_report_in
from dc_servo_friction.rosenv import ros_env
from dc_servo_friction.shutdown import stop_in_order

NODE_EXES = ("drive", "model", "controller", "reference")
_DOMAINS = itertools.count((os.getpid() * 13) % 60 + 101)


def fresh_domain() -> int:
    """A domain id for one test (101..230, distinct within this pytest process)."""
    return 101 + (next(_DOMAINS) - 101) % 130


def node_command(exe: str, bin_dir: Path | None = None) -> list[str]:
    """Command of a node executable: ``bin_dir/exe`` (an install), the venv's script, or ``python -m``."""
    for d in (bin_dir, Path(sys.executable).parent):
        if d is not None and (d / exe).is_file():
            return [str(d / exe)]
    return [sys.executable, "-m", f"dc_servo_friction.nodes.{exe}"]


def ros_args(params: Mapping[str, Any]) -> list[str]:
    """``--ros-args -p k:=v ...`` for a mapping of parameters."""
    out = ["--ros-args"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        out += ["-p", f"{key}:={text}"]
    return out


@dataclass
class NodeProc:
    """A node process with its stdout and stderr in files."""

    name: str
    proc: subprocess.Popen[bytes]
    out_path: Path
    err_path: Path
    returncode: int | None = None

    def stop(self, timeout: float = 30.0, send: bool = True) -> int:
        """SIGINT, wait (then SIGKILL on timeout: the test fails on the code); return the exit code."""
        if send and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.returncode = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
            self.returncode = -9999
        return self.returncode

    def kill(self) -> None:
        """SIGKILL (fault injection)."""
        self.proc.kill()
        self.returncode = self.proc.wait(timeout=5.0)

    @property
    def stdout(self) -> str:
        """Everything written to stdout so far."""
        return self.out_path.read_text(encoding="utf-8", errors="replace")

    @property
    def stderr(self) -> str:
        """Everything written to stderr so far."""
        return self.err_path.read_text(encoding="utf-8", errors="replace")

    def timing_report(self) -> dict[str, Any]:
        """The timing report printed at shutdown (its TIMING_JSON line)."""
        report = timing_report_in(self.stdout)
        if report is not None:
            return report
        msg = f"{self.name}: no TIMING_JSON in stdout:\n{self.stdout[-2000:]}\n{self.stderr[-2000:]}"
        raise AssertionError(msg)


@dataclass
class Cluster:
    """Node processes of one test in one domain."""

    domain: int
    tmp: Path
    bin_dir: Path | None = None
    procs: list[NodeProc] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        """Environment of every process of this cluster."""
        env = ros_env(domain_id=self.domain, force_localhost=True)
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def start(self, exe: str, params: Mapping[str, Any] | None = None, extra: Sequence[str] = ()) -> NodeProc:
        """Start one node executable with ``-p`` parameters."""
        n = sum(1 for p in self.procs if p.name == exe)
        out, err = self.tmp / f"{exe}{n}.out", self.tmp / f"{exe}{n}.err"
        cmd = [*node_command(exe, self.bin_dir), *ros_args(params or {}), *extra]
        proc = subprocess.Popen(
            cmd, env=self.env, stdin=subprocess.DEVNULL, stdout=out.open("wb"), stderr=err.open("wb")
        )
        node = NodeProc(exe, proc, out, err)
        self.procs.append(node)
        return node

    def stop_all(self) -> dict[str, int]:
        """SIGINT every running process, one at a time in `dc-servo run`'s order; return name -> exit code.

        One at a time as `dc-servo run` does (see dc_servo_friction.shutdown): a node must not
        destroy its participant while its peers' departures arrive.
        """
        order = sorted(self.procs, key=lambda p: STOP_ORDER.index(p.name) if p.name in STOP_ORDER else len(STOP_ORDER))
        stop_in_order([p.proc for p in order], grace_s=30.0)  # escalated: the test then fails on the code
        return {f"{p.name}#{i}": p.stop(send=False) for i, p in enumerate(self.procs)}


class Probe:
    """An in-test rclpy node on the cluster's domain that records and publishes topics."""

    def __init__(self, domain: int, rt_priority: int = 0) -> None:
        """Create the node in its own Context (SCHED_FIFO at ``rt_priority`` while it lives, if > 0)."""
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("probe", context=self.context)
        self.executor = EventsExecutor(context=self.context)  # the probe records 7 kHz of messages
        self.executor.add_node(self.node)
        self.messages: dict[str, list[Any]] = {}
        self.arrivals: dict[str, list[float]] = {}
        self.subscriptions: dict[str, Any] = {}
        self._rt = rt_priority > 0 and _set_scheduler(os.SCHED_FIFO, rt_priority)

    def record(self, topic: str, msg_type: Any, qos: Any = None) -> list[Any]:
        """Subscribe to ``topic`` and keep every message (list returned, filled while spinning)."""
        from dc_servo_friction.nodes.common import data_qos

        box: list[Any] = self.messages.setdefault(topic, [])
        times = self.arrivals.setdefault(topic, [])

        def cb(msg: Any) -> None:
            box.append(msg)
            times.append(time.monotonic())

        self.subscriptions[topic] = self.node.create_subscription(
            msg_type, topic, cb, qos if qos is not None else data_qos()
        )
        return box

    def wait_matched(self, topics: Iterable[str], timeout: float) -> None:
        """Wait until this probe's own readers of ``topics`` have matched a publisher each.

        A publisher that sees this probe matched may still publish before the probe's reader has
        matched it (discovery is not symmetric); such samples never reach a volatile reader.
        """
        names = list(topics)
        what = f"publishers matched on {names}"
        self.wait_for(lambda: all(self.subscriptions[t].get_publisher_count() > 0 for t in names), timeout, what)

    def publisher(self, topic: str, msg_type: Any) -> Any:
        """A publisher with the data QoS."""
        from dc_servo_friction.nodes.common import data_qos

        return self.node.create_publisher(msg_type, topic, data_qos())

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``predicate()`` or fail after ``timeout`` s naming ``what``."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                msg = f"timed out after {timeout:g} s waiting for {what}"
                raise AssertionError(msg)
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        """Spin (collect messages) for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def diagnostics_of(self, node_name: str) -> list[dict[str, str]]:
        """Key/values of every recorded diagnostics status of ``node_name``."""
        out = []
        for arr in self.messages.get("diagnostics", []):
            for st in arr.status:
                if st.name.endswith("/" + node_name) or st.name == node_name:
                    kv = {v.key: v.value for v in st.values}
                    kv["_level"] = str(int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else st.level)
                    kv["_message"] = st.message
                    out.append(kv)
        return out

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.node.destroy_node()
        self.context.try_shutdown()
        if self._rt:
            _set_scheduler(os.SCHED_OTHER, 0)


def _set_scheduler(policy: int, priority: int) -> bool:
    """Set the policy of every thread of this process; False without the permission."""
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
    except OSError:
        return False
    return True


def stamps_ns(msgs: Iterable[Any]) -> list[int]:
    """Header stamps [ns] of messages."""
    return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]


def no_traceback(*texts: str) -> bool:
    """True if none of the texts holds a Python traceback."""
    return not any("Traceback" in t for t in texts)


def wait_until(predicate: Callable[[], bool], timeout: float, what: str, poll: float = 0.05) -> None:
    """Poll ``predicate`` (no ROS) until true or fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            msg = f"timed out after {timeout:g} s waiting for {what}"
            raise AssertionError(msg)
        time.sleep(poll)


#: The parameter file every node of :func:`start_all_and_sigint` reads.
CONFIG = Path(__file__).resolve().parent.parent / "config" / "dc_servo.yaml"


def start_all_and_sigint(commands: dict[str, list[str]], env: dict[str, str], tmp: Path) -> None:
    """Start every executable at once, each alone in a domain of its own; then SIGINT them."""
    procs = {}
    for exe, cmd in commands.items():
        env = {**env, "ROS_DOMAIN_ID": str(fresh_domain())}
        extra = ["-p", f"output:={tmp / 'bag'}"] if exe == "recorder" else []
        err = (tmp / f"{exe}.err").open("wb")
        out = (tmp / f"{exe}.out").open("wb")
        args = [*cmd, "--ros-args", "--params-file", str(CONFIG), "-p", "timing.peer_log_period:=0.5", *extra]
        procs[exe] = subprocess.Popen(args, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL)

    def text(exe: str) -> str:
        return (tmp / f"{exe}.err").read_text(errors="replace") + (tmp / f"{exe}.out").read_text(errors="replace")

    try:
        for exe in commands:
            if exe == "recorder":
                wait_until(lambda: "recorder" in text("recorder") or procs["recorder"].poll() is not None, 60.0, exe)
            else:
                wait_until(lambda e=exe: "waiting for" in text(e) or procs[e].poll() is not None, 60.0, exe)
            assert procs[exe].poll() is None, f"{exe} exited early:\n{text(exe)}"
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {exe: p.wait(timeout=20.0) for exe, p in procs.items()}
    assert codes == dict.fromkeys(commands, 0), {e: text(e)[-1500:] for e, c in codes.items() if c}
    for exe in commands:
        assert no_traceback(text(exe)), text(exe)
