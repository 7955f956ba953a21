"""Helpers of the node tests: node processes of one test in one domain, on the public system library.

Every test uses its own ROS domain (:func:`~dc_servo_friction.rosenv.private_domain_id`) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the in-test :class:`~dc_servo_friction.system.Probe` uses
its own rclpy Context on that domain. Waits are explicit, with timeouts, never bare sleeps.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dc_servo_friction.core.names import NODE_NAMES
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env
from dc_servo_friction.system.plan import node_command, ros_args, stop_rank
from dc_servo_friction.system.process import NodeProcess
from dc_servo_friction.system.stop import stop_in_order

#: The four loop nodes (the recorder has tests of its own).
NODE_EXES = tuple(n for n in NODE_NAMES if n != "recorder")


@dataclass
class Cluster:
    """Node processes of one test in one domain, each started alone with ``-p`` parameters.

    Unlike :class:`~dc_servo_friction.system.ServoSystem` (one planned system), a test starts the
    nodes it needs one by one, twice the same one, or with faulty arguments, and kills them.
    """

    domain: int
    tmp: Path
    bin_dir: Path | None = None
    procs: list[NodeProcess] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        """Environment of every process of this cluster."""
        env = ros_env(domain_id=self.domain, force_localhost=True)
        env["PYTHONUNBUFFERED"] = "1"
        return env

    def command_prefix(self, exe: str) -> list[str]:
        """What runs the node's command (nothing here; e.g. ``ip netns exec NS`` in a subclass)."""
        return []

    def start(self, exe: str, params: Mapping[str, Any] | None = None, extra: Sequence[str] = ()) -> NodeProcess:
        """Start one node executable with ``-p`` parameters; stdout and stderr in files of their own."""
        n = sum(1 for p in self.procs if p.name == exe)
        out, err = self.tmp / f"{exe}{n}.out", self.tmp / f"{exe}{n}.err"
        cmd = [*self.command_prefix(exe), *node_command(exe, self.bin_dir), *ros_args(params or {}), *extra]
        node = NodeProcess(exe, cmd, self.env, out, err_log=err)
        self.procs.append(node)
        return node

    def stop_all(self) -> dict[str, int]:
        """SIGINT every running process, one at a time in `dc-servo run`'s order; return name#i -> exit code."""
        order = sorted(self.procs, key=lambda p: stop_rank(p.name))
        stop_in_order(order, grace_s=30.0)  # escalated: the test then fails on the code
        return {f"{p.name}#{i}": p.stop(send=False) for i, p in enumerate(self.procs)}


def next_drive_misses(probe: Any) -> int:
    """The drive's deadline misses in its next ``diagnostics`` status (the probe must record that topic)."""
    n = len(probe.diagnostics_of("drive"))
    probe.wait_for(lambda: len(probe.diagnostics_of("drive")) > n, 10.0, "a drive diagnostics status")
    return int(probe.diagnostics_of("drive")[-1]["deadline_misses"])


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
        extra = ["-p", f"recorder.output:={tmp / 'bag'}"] if exe == "recorder" else []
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
