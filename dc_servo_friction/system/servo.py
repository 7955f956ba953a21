"""The servo system as a Python object: start nodes in a private domain, wait, probe, stop in order.

:class:`ServoSystem` is what ``dc-servo run`` does, for scripts and tests that start the nodes
without a launch file. It plans the run (:mod:`dc_servo_friction.system.plan`), writes the
parameters file into its run directory, starts each node as a child process
(:mod:`dc_servo_friction.system.process`) in a ROS domain of its own on loopback, and stops them
one at a time, the recorder last (:mod:`dc_servo_friction.system.stop`), so the bag is complete::

    with ServoSystem(timing="lockstep", out=tmp_path, values={"reference.duration": 0.5}) as system:
        system.wait_done()
    assert system.codes == dict.fromkeys(system.plan.nodes, 0)
    run = read_bag(system.bag)

A subset of the nodes runs the same way (``nodes=["drive", "controller"]``); the topics of the
missing nodes can then be recorded or published by a :meth:`ServoSystem.probe`.

``layout="composed"`` hosts the loop nodes of the plan in one process, the container ``servo``
(:mod:`dc_servo_friction.nodes.servo`), and the recorder in its own; :attr:`ServoSystem.processes`
is then keyed by process (``servo``, ``recorder``), and :attr:`ServoSystem.codes` still by node.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType

from dc_servo_friction.core.names import COMPOSABLE_NODES, CONTAINER_NAME, LAYOUTS
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import duration_s
from dc_servo_friction.core.schema import Value
from dc_servo_friction.rosenv import private_domain_id, ros_env
from dc_servo_friction.system.plan import (
    RECORDER_GRACE_S,
    STOP_GRACE_S,
    NodePlan,
    node_command,
    plan_nodes,
    stop_rank,
)
from dc_servo_friction.system.probe import Probe
from dc_servo_friction.system.process import NodeProcess
from dc_servo_friction.system.stop import stop_in_order

#: Poll period [s] of the waits.
POLL_S = 0.05


class NodeError(RuntimeError):
    """A node exited before the reference was done (or did not get ready in time).

    Attributes:
        node: The node's name.
        code: Its exit code (None: still running, but too late).
        tail: The last lines of its log.
    """

    def __init__(self, node: str, code: int | None, tail: str, what: str = "exited early") -> None:
        """Name the node, its exit code and the end of its log in the message."""
        super().__init__(f"node {node} {what} (exit code {code}); last lines of its log:\n{tail}")
        self.node = node
        self.code = code
        self.tail = tail


class ServoSystem:
    """The nodes of one run as child processes in one ROS domain; a context manager.

    Args:
        timing: ``timing.mode`` of every node (``lockstep``: deterministic, equals the offline engine).
        nodes: The nodes to start (default: all five); see :data:`~dc_servo_friction.system.plan.NODES`.
        out: Run directory: ``params.yaml``, ``logs/<node>.log``, ``bag/`` (with the recorder).
        values: Schema values (dotted keys) for every node; the rest take their defaults.
        storage: The recorder's bag storage.
        domain_id: ``ROS_DOMAIN_ID`` of the nodes and probes (default: a private one of this process).
        rt_priority: Real time only: SCHED_FIFO priority of the drive and the controller (0: none).
        probe_readers: ``drive/state`` readers beyond the planned nodes that the drive waits for
            before sample 0 (a probe that records ``drive/state`` from the start).
        node_args: Node name -> extra ROS arguments after its params file (``["-p", "key:=value"]``).
        echo: Also copy every node's output to stderr, prefixed by its name.
        env: Base environment of the nodes (default: ``os.environ``). Its
            ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is kept if set, else it is ``LOCALHOST``.
        layout: ``processes`` (one process per node) or ``composed`` (the loop nodes in one process).

    Raises:
        ConfigError: ``values`` are not valid (:class:`~dc_servo_friction.core.params.Config`).
        ValueError: Unknown nodes, timing mode, storage or layout.
        FileExistsError: ``out`` already holds a bag.
    """

    def __init__(
        self,
        *,
        timing: str = "lockstep",
        nodes: Iterable[str] | None = None,
        out: str | Path = "out/system",
        values: Mapping[str, Value] | None = None,
        storage: str = "mcap",
        domain_id: int | None = None,
        rt_priority: int = 0,
        probe_readers: int = 0,
        node_args: Mapping[str, Sequence[str]] | None = None,
        echo: bool = False,
        env: Mapping[str, str] | None = None,
        layout: str = "processes",
    ) -> None:
        """Plan the run (nothing starts before :meth:`start`)."""
        if layout not in LAYOUTS:
            msg = f"layout {layout!r}: expected one of {', '.join(LAYOUTS)}"
            raise ValueError(msg)
        self.layout = layout
        self.out = Path(out)
        if (self.out / "bag").exists():
            msg = f"{self.out / 'bag'}: a bag already exists there: choose another run directory"
            raise FileExistsError(msg)
        self.plan: NodePlan = plan_nodes(
            dict(values or {}),
            timing,
            nodes=nodes,
            bag=self.out / "bag",
            storage=storage,
            rt_priority=rt_priority,
            extra_state_readers=probe_readers,
        )
        self.config = Config.from_values(self.plan.values)
        self.domain_id = private_domain_id() if domain_id is None else domain_id
        self.env = ros_env(env, domain_id=self.domain_id)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.node_args = {n: list(a) for n, a in (node_args or {}).items()}
        self.echo = echo
        self.processes: dict[str, NodeProcess] = {}
        self._probes: list[Probe] = []
        self._stopped = False

    @property
    def bag(self) -> Path | None:
        """The recorder's bag directory (None without the recorder)."""
        return self.plan.bag

    @property
    def sim_duration_s(self) -> float:
        """Simulated duration [s] of the reference."""
        return duration_s(self.config.reference, self.config.friction.vs)

    def default_timeout_s(self) -> float:
        """A generous wall-time limit [s] of the whole run for :meth:`wait_done`."""
        per_sim_s = 3.0 if self.plan.values["timing.mode"] == "realtime" else 5.0
        return 60.0 + per_sim_s * self.sim_duration_s

    def start(self) -> ServoSystem:
        """Write ``params.yaml`` and start every planned node in spawn order; return self."""
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        params = self.plan.write(self.out / "params.yaml")
        try:
            for name, hosted in self.process_plan():
                extra = [a for n in hosted for a in self.node_args.get(n, ())]
                if name == CONTAINER_NAME:
                    cmd = [*node_command(name), "--nodes", ",".join(hosted), "--ros-args", "--params-file"]
                    cmd += [str(params), *extra]
                else:
                    cmd = self.plan.command(name, params, extra)
                log = self.out / "logs" / f"{name}.log"
                self.processes[name] = NodeProcess(name, cmd, self.env, log, echo=self.echo, nodes=hosted)
        except BaseException:
            self.stop(failed=True)
            raise
        return self

    def process_plan(self) -> list[tuple[str, tuple[str, ...]]]:
        """(process name, its nodes) in spawn order: one per node, or the container and the recorder."""
        if self.layout == "processes":
            return [(n, (n,)) for n in self.plan.nodes]
        hosted = tuple(n for n in COMPOSABLE_NODES if n in self.plan.nodes)
        out: list[tuple[str, tuple[str, ...]]] = [("recorder", ("recorder",))] if "recorder" in self.plan.nodes else []
        return [*out, (CONTAINER_NAME, hosted)] if hosted else out

    def process_of(self, node: str) -> NodeProcess | None:
        """The process that hosts ``node`` (None: not started, or not planned)."""
        return next((p for p in self.processes.values() if node in p.nodes), None)

    def __enter__(self) -> ServoSystem:
        """Start the system (:meth:`start`)."""
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        """Stop the system (:meth:`stop`; quickly after an exception)."""
        self.stop(failed=exc_type is not None)

    def probe(self, rt_priority: int = 0, name: str = "probe") -> Probe:
        """A :class:`~dc_servo_friction.system.probe.Probe` on this system's domain, closed by :meth:`stop`."""
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
        p = Probe(self.domain_id, rt_priority=rt_priority, name=name)
        self._probes.append(p)
        return p

    @property
    def reference_done(self) -> bool:
        """True once the reference node has exited 0 after its last sample."""
        ref = self.process_of("reference")
        return ref is not None and ref.poll() == 0

    def failures(self) -> list[tuple[str, int]]:
        """(process, exit code) of every process that has exited, except the reference's with 0."""
        out = []
        for n, p in self.processes.items():
            rc = p.poll()
            if rc is not None and not ("reference" in p.nodes and rc == 0):
                out.append((n, rc))
        return out

    def _check(self) -> None:
        for n, rc in self.failures():
            raise NodeError(n, rc, self.processes[n].tail())

    def _pause(self) -> None:
        """Let time pass: spin the probes (their messages keep arriving), else sleep."""
        if self._probes:
            for p in self._probes:
                p.spin_for(POLL_S / len(self._probes))
        else:
            time.sleep(POLL_S)

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Wait until every planned node is in the domain's ROS graph (seen by a probe of this system).

        Raises:
            NodeError: A node exited, or was not seen within ``timeout`` s.
        """
        probe = self._probes[0] if self._probes else self.probe(name="ready_probe")
        end = time.monotonic() + timeout
        wanted = set(self.plan.nodes)
        while not wanted <= set(probe.node.get_node_names()):
            self._check()
            if time.monotonic() > end:
                missing = sorted(wanted - set(probe.node.get_node_names()))
                host = self.process_of(missing[0])
                tail = "" if host is None else host.tail()
                raise NodeError(missing[0], None, tail, f"not ready after {timeout:g} s")
            self._pause()

    def wait_done(self, timeout: float | None = None) -> float:
        """Wait until the reference node is done; return the wall time [s] waited.

        Raises:
            NodeError: A node exited early (the reference not with 0), or the reference was not
                done within ``timeout`` s (default :meth:`default_timeout_s`).
            ValueError: The plan has no reference node.
        """
        ref = self.process_of("reference")
        if ref is None:
            msg = "wait_done: the reference node is not part of this system"
            raise ValueError(msg)
        limit = self.default_timeout_s() if timeout is None else timeout
        start = time.monotonic()
        while not self.reference_done:
            self._check()
            if time.monotonic() - start > limit:
                raise NodeError("reference", None, ref.tail(), f"not done after {limit:g} s")
            self._pause()
        return time.monotonic() - start

    def stop(self, failed: bool = False, grace_s: float | None = None) -> dict[str, int | None]:
        """Stop the nodes one at a time (the recorder last, so it closes its bag); return their exit codes.

        Each node gets SIGINT, then SIGTERM and SIGKILL on timeouts: after ``grace_s`` (default
        :data:`~dc_servo_friction.system.plan.STOP_GRACE_S`, the recorder
        :data:`~dc_servo_friction.system.plan.RECORDER_GRACE_S`), or quickly (1 s) when ``failed``.
        Then the probes of this system are closed. A second call only returns the codes.
        """
        if not self._stopped:
            self._stopped = True
            ordered = sorted(self.processes.values(), key=lambda p: min(stop_rank(n) for n in p.nodes))
            if failed:
                stop_in_order(ordered, grace_s=1.0 if grace_s is None else grace_s, term_s=0.5)
            else:
                loop = [p for p in ordered if p.name != "recorder"]
                stop_in_order(loop, grace_s=STOP_GRACE_S if grace_s is None else grace_s)
                recorder = [p for p in ordered if p.name == "recorder"]
                stop_in_order(recorder, grace_s=RECORDER_GRACE_S if grace_s is None else grace_s)
            for p in ordered:
                p.wait(timeout=10.0)
            for probe in self._probes:
                probe.close()
        return self.codes

    @property
    def codes(self) -> dict[str, int | None]:
        """Node -> exit code of its process (None while it runs), in spawn order."""
        out: dict[str, int | None] = {}
        for n in self.plan.nodes:
            p = self.process_of(n)
            if p is not None:
                out[n] = p.returncode
        return out
