"""Two hosts: drive + recorder in one network namespace, controller + model + reference in another.

The namespaces are joined by a veth pair this test creates (as root) and removes, with addresses of
the benchmarking range 198.18.0.0/15 that exist only inside the two namespaces. Discovery goes through
``ROS_STATIC_PEERS`` (the two addresses) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: no multicast,
and nothing leaves the namespaces. Skipped, with the reason, where namespaces cannot be made.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, wait_until

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system.plan import node_command

#: Which host runs which node.
HOST_OF = {"drive": 0, "recorder": 0, "controller": 1, "model": 1, "reference": 1}


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=False)


@dataclass(frozen=True)
class TwoHosts:
    """Two network namespaces and their addresses on the veth pair between them."""

    netns: tuple[str, str]
    addresses: tuple[str, str]


def _wait_link_up(netns: str, dev: str, timeout_s: float = 10.0) -> None:
    """Wait until ``dev`` in ``netns`` is operationally up (carrier on both ends of the pair).

    Fast DDS lists the interfaces once, when a participant is created, and skips those not running
    yet; a node started in the moment after ``ip link set up`` would be reachable on loopback only.
    """
    wait_until(lambda: "state UP" in _ip("-n", netns, "-o", "link", "show", "dev", dev).stdout, timeout_s, f"{dev} up")


def _namespace_or_skip(name: str, created: list[str]) -> None:
    if shutil.which("ip") is None:
        pytest.skip("no 'ip' command (iproute2): cannot create network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    done = _ip("netns", "add", name)
    if done.returncode != 0:
        pytest.skip(f"cannot create a network namespace: {done.stderr.strip()}")
    created.append(name)


@pytest.fixture
def two_hosts() -> Iterator[TwoHosts]:
    """Create two namespaces joined by a veth pair; remove both afterwards (the pair goes with them)."""
    tag = os.getpid() % 100000
    netns = (f"dcs{tag}a", f"dcs{tag}b")
    subnet = 18 + tag % 2  # 198.18.0.0/15: two /16s
    third = tag % 250 + 1
    addresses = (f"198.{subnet}.{third}.1", f"198.{subnet}.{third}.2")
    created: list[str] = []
    try:
        for ns in netns:
            _namespace_or_skip(ns, created)
        veth = (f"v{tag}a", f"v{tag}b")
        steps = [
            ("link", "add", veth[0], "netns", netns[0], "type", "veth", "peer", "name", veth[1], "netns", netns[1])
        ]
        for ns, dev, addr in zip(netns, veth, addresses, strict=True):
            steps += [
                ("-n", ns, "addr", "add", f"{addr}/24", "dev", dev),
                ("-n", ns, "link", "set", dev, "up"),
                ("-n", ns, "link", "set", "lo", "up"),
            ]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"cannot set up the veth pair (ip {' '.join(step)}): {done.stderr.strip()}")
        for ns, dev in zip(netns, veth, strict=True):
            _wait_link_up(ns, dev)
        yield TwoHosts(netns, addresses)
    finally:
        for ns in created:
            _ip("netns", "del", ns)


@dataclass
class SplitCluster(Cluster):
    """A cluster whose nodes run in the namespace :data:`HOST_OF` names, found through static peers."""

    hosts: TwoHosts | None = field(default=None)

    @property
    def env(self) -> dict[str, str]:
        """Loopback-only automatic discovery plus the two hosts as static peers."""
        env = super().env
        assert self.hosts is not None
        env["ROS_STATIC_PEERS"] = ";".join(self.hosts.addresses)
        return env

    def command_prefix(self, exe: str) -> list[str]:
        """``ip netns exec`` into the node's host."""
        assert self.hosts is not None
        return ["ip", "netns", "exec", self.hosts.netns[HOST_OF[exe]]]


def _run(
    cluster: SplitCluster, params: dict[str, object], bag: Path, timeout_s: float, rt_priority: int = 0
) -> dict[str, int]:
    """Start the five nodes (drive last), wait for the reference to finish, stop all; return the exit codes.

    ``rt_priority`` > 0 runs the loop's two nodes (drive, controller) under SCHED_FIFO, as `dc-servo run` does.
    """
    try:
        cluster.start("recorder", {**params, "recorder.output": str(bag)})
        for exe in ("model", "controller", "reference", "drive"):
            critical = rt_priority > 0 and exe in ("drive", "controller")
            cluster.start(exe, {**params, "timing.rt_priority": rt_priority} if critical else params)
        ref = next(p for p in cluster.procs if p.name == "reference")
        wait_until(lambda: ref.poll() is not None, timeout_s, "the reference node to finish the run")
        assert ref.returncode == 0, ref.stderr[-3000:]
    finally:
        codes = cluster.stop_all()
    assert no_traceback(*(p.stderr for p in cluster.procs))
    return codes


def _params(mode: str) -> dict[str, object]:
    return {
        "timing.mode": mode,
        "compensation.mode": "model_following",
        "reference.duration": 0.5,
        "timing.wait_subscribers": 1,
        "timing.drive_state_subscribers": 4,
    }


def test_lockstep_across_two_hosts_equals_the_offline_engine(two_hosts: TwoHosts, tmp_path: Path) -> None:
    params = _params("lockstep")
    cluster = SplitCluster(fresh_domain(), tmp_path, hosts=two_hosts)
    codes = _run(cluster, params, tmp_path / "bag", 120.0)
    assert all(rc == 0 for rc in codes.values()), codes
    expected = simulate(Config.from_values(params)).signals
    run = read_bag(tmp_path / "bag")
    n = len(expected["theta"])
    assert run.signals["theta"].size >= n
    assert np.max(np.abs(run.signals["theta"][:n] - expected["theta"])) <= 1e-9
    np.testing.assert_allclose(run.signals["voltage"][:n], expected["voltage"], rtol=0, atol=1e-9)


# A real-time run on a shared 2-core machine can lose its deadlines to a neighbour's burst: rerun up to twice.
@pytest.mark.flaky(reruns=2)
def test_realtime_across_two_hosts_closes_the_loop(two_hosts: TwoHosts, tmp_path: Path) -> None:
    # inverse_model follows the paper reference (offline max error 0.18 of the amplitude over 1 s), where
    # model_following stays stuck (0.98 of it), so only with it a loop that is not closed fails this test.
    params = {**_params("realtime"), "reference.duration": 1.0, "compensation.mode": "inverse_model"}
    cluster = SplitCluster(fresh_domain(), tmp_path, hosts=two_hosts)
    codes = _run(cluster, params, tmp_path / "bag", 120.0, rt_priority=20)
    assert all(rc == 0 for rc in codes.values()), codes
    drive = next(p for p in cluster.procs if p.name == "drive").timing_report()
    in_time = drive["counters"]["ticks_in_time"] / max(1, drive["samples"])
    run = read_bag(tmp_path / "bag")
    error = np.abs(run.signals["theta"] - run.signals["reference"])
    amplitude = float(np.nanmax(np.abs(run.signals["reference"])))
    print(f"two hosts, real time: {in_time:.1%} of {drive['samples']} in time, max error {np.nanmax(error):.3g} rad")
    # How many commands arrive in time depends on the machine's load (a benchmark figure, not a test);
    # that the controller's commands cross the veth pair and move the drive after the reference does not.
    assert drive["counters"]["ticks_in_time"] > 0, drive["counters"]
    assert np.nanmax(error) < 0.5 * amplitude, "the loop did not follow the reference"


def test_a_node_started_before_its_link_is_up_says_so(tmp_path: Path) -> None:
    """A namespace with loopback only, as a machine at boot: the node warns that it is reachable on loopback only."""
    created: list[str] = []
    ns = f"dcs{os.getpid() % 100000}c"
    try:
        _namespace_or_skip(ns, created)
        _ip("-n", ns, "link", "set", "lo", "up")
        cluster = Cluster(fresh_domain(), tmp_path)
        env = {**cluster.env, "ROS_STATIC_PEERS": "198.18.0.1;198.18.0.2"}
        err = tmp_path / "drive.err"
        with err.open("wb") as sink:
            proc = subprocess.Popen(
                ["ip", "netns", "exec", ns, *node_command("drive")], env=env, stdout=subprocess.DEVNULL, stderr=sink
            )
            try:
                wait_until(lambda: "warning" in err.read_text() or proc.poll() is not None, 60.0, "the warning")
            finally:
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout=30.0)
        text = err.read_text()
        assert "drive: warning: ROS_STATIC_PEERS names 198.18.0.1, 198.18.0.2" in text, text
        assert "reachable on loopback only" in text, text
    finally:
        for name in created:
            _ip("netns", "del", name)
