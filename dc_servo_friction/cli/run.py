"""`dc-servo run`: the five ROS nodes as separate OS processes, without a launch file.

Spawns ``recorder``, ``model``, ``controller``, ``reference`` and ``drive`` (the executables
`ros2 run` finds: the console scripts next to this Python, else ``python -m
dc_servo_friction.nodes.<name>``) with one parameter file written into the run's directory (every
schema value of this run, in ROS params-file form), in an isolated ROS domain
(:func:`dc_servo_friction.rosenv.ros_env`). The drive waits until all its subscribers are matched,
so sample 0 reaches everyone. The run ends when the reference node exits 0 after its last sample
("reference done"); then the drive, controller, model and last the recorder (so it writes
everything) get SIGINT, one at a time, each escalated to SIGTERM and SIGKILL on timeouts. Every
exit code is checked. One at a time, because Fast DDS 2.14 can livelock a node whose participant
is destroyed while the peers' departures arrive (:mod:`dc_servo_friction.shutdown`).

The nodes run in a process group of their own, so a Ctrl-C in the terminal reaches only
`dc-servo run`, which then stops them in the same order (SIGTERM is handled the same way); a
node whose supervisor dies gets SIGTERM from the kernel (``PR_SET_PDEATHSIG``, see
:data:`SUPERVISOR_ENV`). If a node exits before the reference is done, the others are stopped at
once, one at a time (SIGINT, then SIGTERM and SIGKILL), the bag is kept, and the run names the
node and its exit code and exits 1. Each node's output (stdout and stderr) goes to
``<out>/logs/<node>.log``; the tail of a failed node's log is printed. At the end the bag's
analysis is printed (dc-servo analyze).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from dc_servo_friction.cli.common import EXIT_USAGE, CliError, add_config_options, config_values
from dc_servo_friction.contract import TIMING_JSON
from dc_servo_friction.core.names import STORAGES, TIMING_MODES
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import duration_s
from dc_servo_friction.core.schema import NODE_KEYS, SCHEMA, Value, node_only_keys, validate_value
from dc_servo_friction.rosenv import SUPERVISOR_ENV, ros_env
from dc_servo_friction.shutdown import stop_in_order

#: Spawn order: the recorder first (it subscribes to everything), the drive last (it waits anyway).
NODES: tuple[str, ...] = ("recorder", "model", "controller", "reference", "drive")
#: Stop order after the run: the loop first, the recorder last.
STOP_ORDER: tuple[str, ...] = ("drive", "controller", "model", "reference", "recorder")
#: After the run: SIGINT, then SIGTERM after this long [s] (the loop nodes; the recorder gets
#: RECORDER_GRACE_S to close its bag). Above every node's timing.stop_timeout, so a node stuck in
#: its teardown reports itself (stacks, exit 1) before it is escalated.
STOP_GRACE_S = 5.0
RECORDER_GRACE_S = 15.0
#: Parameter names of the recorder node (see dc_servo_friction/nodes/recorder.py).
RECORDER_OUTPUT_PARAM = "recorder.output"
RECORDER_STORAGE_PARAM = "recorder.storage"


#: The nodes on the loop's critical path (drive -> controller -> drive).
CRITICAL_NODES = ("drive", "controller")


def add_rt_priority(per_node: dict[str, dict[str, Any]], priority: int) -> None:
    """SCHED_FIFO at ``priority`` for the critical path, ``priority - 1`` for the recorder (0: none).

    All five nodes together need about 1.9 of this machine's 2 cores at 1 kHz. Under SCHED_FIFO for all
    of them the kernel's real-time throttling (95 % of each second) pauses the whole loop. The drive and
    the controller (about 1.05 cores) and the recorder (about 0.35, and it must keep up or the reliable
    keep-last history overwrites what it has not taken) stay below that; the model and the reference, which
    catch up on their own, keep ordinary scheduling (README, "Performance").
    """
    if priority > 0:
        for n in CRITICAL_NODES:
            per_node.setdefault(n, {})["timing.rt_priority"] = priority
        if "recorder" in per_node:
            per_node["recorder"]["timing.rt_priority"] = max(1, priority - 1)


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo run`."""
    add_config_options(parser)
    parser.add_argument(
        "--timing",
        choices=TIMING_MODES,
        default="lockstep",
        help="timing.mode of the nodes (default lockstep: deterministic, equals dc-servo simulate)",
    )
    parser.add_argument("--out", metavar="DIR", help="run directory: bag, params.yaml, logs/ (default out/run-<time>)")
    parser.add_argument("--storage", choices=STORAGES, default="mcap", help="bag storage (default mcap)")
    parser.add_argument(
        "--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID (default: kept if set, else isolated)"
    )
    parser.add_argument("--no-recorder", action="store_true", help="run the four loop nodes only (no bag)")
    parser.add_argument("--timeout", type=float, metavar="S", help="wall-time limit of the run (default generous)")
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="P",
        help="real time only: SCHED_FIFO priority of the drive and controller (P-1: recorder); 0: off",
    )
    parser.add_argument("--verbose", action="store_true", help="echo every node's output, prefixed by its name")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument(
        "--node-arg",
        action="append",
        default=[],
        metavar="NODE=ARG",
        dest="node_args",
        help=argparse.SUPPRESS,  # extra ROS argument for one node (tests: make a node fail on purpose)
    )


def node_command(name: str) -> list[str]:
    """The command that starts executable ``name`` (console script next to Python, else -m)."""
    script = Path(sys.executable).parent / name
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", f"dc_servo_friction.nodes.{name}"]


def recorder_available() -> bool:
    """False while the recorder is still the placeholder."""
    try:
        import dc_servo_friction.nodes.recorder as rec

        text = Path(rec.__file__).read_text(encoding="utf-8")
    except (ImportError, OSError):
        return False
    return "not implemented yet" not in text


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys to nested mappings (``drive.R_A`` -> ``{'drive': {'R_A': ...}}``)."""
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *groups, leaf = key.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = value
    return tree


def params_document(values: Mapping[str, Value], per_node: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A ROS params-file document: every schema value under ``/**``, node-only ones per node.

    Each node's section holds the node-only keys only it declares
    (:func:`~dc_servo_friction.core.schema.node_only_keys`), then ``per_node``'s entries.
    """
    full = {spec.key: values.get(spec.key, spec.default) for spec in SCHEMA}
    doc: dict[str, Any] = {"/**": {"ros__parameters": nest(full)}}
    for node in dict.fromkeys([*NODE_KEYS, *per_node]):
        params = {k: full[k] for k in node_only_keys(node)} if node in NODE_KEYS else {}
        params.update(per_node.get(node, {}))
        if params:
            doc[node] = {"ros__parameters": nest(params)}
    return doc


_CONFIG_HEADER = """\
# Every parameter of the system with its default, in ROS 2 params-file form.
#
#   ros2 run dc_servo_friction drive --ros-args --params-file config/dc_servo.yaml
#   dc-servo simulate --config config/dc_servo.yaml     (dc-servo run --config ... as well)
#
# "/**" holds every key of the one schema (dc_servo_friction/core/schema.py; `dc-servo params`
# lists units, ranges and descriptions); each node declares only the keys it uses (NODE_KEYS there).
# The per-node sections repeat the node-only parameters (timing.*, recorder.*) only that node uses.
# Regenerate: python -c "from dc_servo_friction.cli.run import write_default_config as w; w()"
# test/test_nodes_config.py checks that this file equals the schema's defaults.
"""


def write_default_config(path: str | Path = "config/dc_servo.yaml") -> None:
    """Write the defaults params file (every schema key under ``/**``, node-only keys per node)."""
    import yaml

    from dc_servo_friction.core.schema import defaults

    d = defaults()
    doc = params_document(d, {})
    Path(path).write_text(_CONFIG_HEADER + yaml.safe_dump(doc, sort_keys=False, width=120), encoding="utf-8")


class Child:
    """One node process; its merged output goes to a log file (and progress lines are parsed)."""

    def __init__(self, name: str, cmd: list[str], env: Mapping[str, str], log: Path, echo: bool) -> None:
        """Start the process and its output reader."""
        self.name = name
        self.log_path = log
        self.progress: tuple[float, float] | None = None
        self._echo = echo
        self._log: IO[str] = log.open("w", encoding="utf-8", buffering=1)  # line by line: `tail -f` works
        self.proc = subprocess.Popen(
            cmd,
            env={**env, SUPERVISOR_ENV: str(os.getpid())},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            process_group=0,  # Ctrl-C reaches only the supervisor, which stops the nodes in order
        )
        self._reader = threading.Thread(target=self._read, name=f"log-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._log.write(line)
            if line.startswith("progress "):
                try:
                    done, total = line.split()[1].split("/")
                    self.progress = (float(done), float(total))
                except ValueError:
                    pass
                continue
            if self._echo:
                sys.stderr.write(f"[{self.name}] {line}")
        self._log.flush()

    def poll(self) -> int | None:
        """Exit code, or None while running."""
        return self.proc.poll()

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` if the process still runs."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def finish(self) -> None:
        """Wait for the output reader and close the log."""
        self._reader.join(timeout=5.0)
        self._log.close()

    def tail(self, n: int = 20) -> str:
        """Last ``n`` lines of the log."""
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        lines = [ln for ln in lines if not ln.startswith(("progress ", TIMING_JSON))]
        return "\n".join(lines[-n:])


def in_stop_order(children: list[Child]) -> list[Child]:
    """``children`` sorted by :data:`STOP_ORDER`."""
    return sorted(children, key=lambda c: STOP_ORDER.index(c.name))


def _sigterm_as_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _default_out() -> Path:
    return Path("out") / ("run-" + _dt.datetime.now().strftime("%Y%m%d-%H%M%S"))


def run(args: argparse.Namespace) -> int:
    """Run the five nodes; exit 0 if every node exited 0 after the reference ended."""
    import yaml

    values = config_values(args)
    values["timing.mode"] = validate_value("timing.mode", args.timing)
    config = Config.from_values(values)
    out = Path(args.out) if args.out else _default_out()
    bag = out / "bag"
    if bag.exists():
        raise CliError(f"{bag}: a bag already exists there: choose another --out", EXIT_USAGE)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    use_recorder = not args.no_recorder and recorder_available()
    if not args.no_recorder and not use_recorder:
        print("dc-servo run: the recorder is not available yet: running without a bag", file=sys.stderr)
    names = [n for n in NODES if use_recorder or n != "recorder"]
    per_node: dict[str, dict[str, Any]] = {
        "drive": {"timing.drive_state_subscribers": 4 if use_recorder else 3},
    }
    if use_recorder:
        per_node["recorder"] = {RECORDER_OUTPUT_PARAM: str(bag), RECORDER_STORAGE_PARAM: args.storage}
        # Every data topic waits for its recorder subscription before the loop starts: sample 0 is in the bag.
        values["timing.wait_subscribers"] = 1
    if args.timing == "realtime":
        # Lock-step is deterministic: priority would only make the loop outrun the recorder.
        add_rt_priority(per_node, args.rt_priority)
    if args.timing == "lockstep":
        for n in names:
            if n != "drive":
                per_node.setdefault(n, {})["use_sim_time"] = True
    params = out / "params.yaml"
    params.write_text(yaml.safe_dump(params_document(values, per_node), sort_keys=False), encoding="utf-8")
    extra: dict[str, list[str]] = {}
    for item in args.node_args:
        node, sep, arg = item.partition("=")
        if not sep or node not in NODES:
            raise CliError(f"--node-arg {item!r}: expected NODE=ARG with NODE one of {', '.join(NODES)}")
        extra.setdefault(node, []).append(arg)
    env = ros_env(domain_id=args.domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    sim_s = duration_s(config.reference, config.friction.vs)
    timeout = args.timeout if args.timeout else 60.0 + (3.0 if args.timing == "realtime" else 5.0) * sim_s
    show = not args.quiet
    tty = sys.stderr.isatty()
    print(
        f"dc-servo run: {args.timing}, {config.compensation.mode} on {config.reference.name}, {sim_s:g} s, "
        f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, out {out}/",
        file=sys.stderr,
    )
    children: list[Child] = []
    previous_term = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    previous_int = signal.getsignal(signal.SIGINT)
    start = time.monotonic()
    failed: list[tuple[str, int]] = []
    done = False
    interrupted = False
    last_shown = 0.0
    try:
        for n in names:
            cmd = [*node_command(n), "--ros-args", "--params-file", str(params), *extra.get(n, [])]
            children.append(Child(n, cmd, env, out / "logs" / f"{n}.log", args.verbose))
        by_name = {c.name: c for c in children}
        ref = by_name["reference"]
        while True:
            for c in children:
                rc = c.poll()
                if rc is None:
                    continue
                if c is ref and rc == 0:
                    done = True
                elif (c.name, rc) not in failed:
                    failed.append((c.name, rc))
            if done or failed:
                break
            now = time.monotonic()
            if now - start > timeout:
                print(f"dc-servo run: timeout after {timeout:g} s", file=sys.stderr)
                failed.append(("timeout", -1))
                break
            if show and ref.progress is not None and (tty or now - last_shown >= 5.0):
                last_shown = now
                t, total = ref.progress
                end = "\r" if tty else "\n"
                sys.stderr.write(f"dc-servo run: sim time {t:8.3f} / {total:.3f} s{end}")
                sys.stderr.flush()
            time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if show and tty:
            sys.stderr.write("\n")
        # Each node in turn (dc_servo_friction.shutdown); the recorder last, with time to close its bag.
        # A second Ctrl-C or SIGTERM must not cut this short: the nodes would then get SIGTERM all
        # at once from the kernel (PR_SET_PDEATHSIG). Every step is bounded by the timeouts.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        ordered = in_stop_order(children)
        if failed or interrupted:
            stop_in_order(ordered, grace_s=STOP_GRACE_S if interrupted else 1.0, term_s=0.5)
        else:
            stop_in_order([c for c in ordered if c.name != "recorder"], grace_s=STOP_GRACE_S)
            stop_in_order([c for c in ordered if c.name == "recorder"], grace_s=RECORDER_GRACE_S)
        for c in children:
            c.finish()
        signal.signal(signal.SIGTERM, previous_term)
        signal.signal(signal.SIGINT, previous_int)
    codes = {c.name: c.proc.returncode for c in children}
    if interrupted:
        print(f"dc-servo run: interrupted; nodes stopped; exit codes {codes}", file=sys.stderr)
        return 130
    if failed:
        for name, rc in failed:
            if name == "timeout":
                continue
            print(f"dc-servo run: node {name} exited early with code {rc}", file=sys.stderr)
            tail = by_name[name].tail()
            if tail:
                print(f"--- last lines of {by_name[name].log_path} ---\n{tail}", file=sys.stderr)
        others = {n: rc for n, rc in codes.items() if n not in dict(failed)}
        print(f"dc-servo run: failed; exit codes {others}; logs in {out}/logs/", file=sys.stderr)
        if use_recorder and bag.exists():
            print(f"dc-servo run: bag kept: {bag}", file=sys.stderr)
        return 1
    bad = {n: rc for n, rc in codes.items() if rc != 0}
    wall = time.monotonic() - start
    print(f"dc-servo run: reference done after {wall:.1f} s wall; exit codes {codes}", file=sys.stderr)
    if bad:
        print(f"dc-servo run: nodes did not stop cleanly: {bad}; logs in {out}/logs/", file=sys.stderr)
        return 1
    if use_recorder:
        try:
            from dc_servo_friction.cli.analyze import analyze_and_report
        except ImportError:
            print(f"bag: {bag}")
            return 0
        try:
            return analyze_and_report([str(bag)], quiet=True)
        except CliError as exc:
            print(f"dc-servo run: cannot analyse {bag}: {exc}", file=sys.stderr)
            return 1
    print(f"logs: {out}/logs/ (no recorder: no bag)")
    return 0
