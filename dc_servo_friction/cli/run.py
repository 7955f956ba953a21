"""`dc-servo run`: the ROS nodes as OS processes, without a launch file.

A thin command over :class:`dc_servo_friction.system.ServoSystem`. ``--layout composed`` (the default)
starts the container ``servo`` with ``drive``, ``controller``, ``model`` and ``reference`` in one process,
and the ``recorder`` in its own; ``--layout processes`` starts one process per node (the executables
`ros2 run` finds: the console scripts next to this Python, else ``python -m dc_servo_friction.nodes.<name>``).
Every process gets one parameter file written into the run's directory (every schema value of this run,
in ROS params-file form), in an isolated ROS domain on loopback (``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE`` are kept if set). The drive waits until all its subscribers are
matched, so sample 0 reaches everyone. The run ends when the reference node has sent its last sample
("reference done"); then the loop's processes and last the recorder (so it writes everything) get
SIGINT, one at a time, each escalated to SIGTERM and SIGKILL on timeouts (:mod:`dc_servo_friction.system.stop`
says why one at a time). Every exit code is checked.

The processes run in a process group of their own, so a Ctrl-C in the terminal reaches only
`dc-servo run`, which then stops them in the same order (SIGTERM is handled the same way); a
process whose supervisor dies gets SIGTERM from the kernel (:mod:`dc_servo_friction.system.process`).
If a process exits before the reference is done, the others are stopped at once, one at a time, the
bag is kept, and the run names it (and its nodes) and its exit code and exits 1. Each process's output
(stdout and stderr) goes to ``<out>/logs/<process>.log`` (``servo.log`` for the composed loop nodes); the
tail of a failed one's log is printed. At the end the bag's analysis is printed (dc-servo analyze).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import signal
import sys
import time
from pathlib import Path

from dc_servo_friction.cli.analyze import analyze_and_report
from dc_servo_friction.cli.common import (
    EXIT_USAGE,
    CliError,
    add_config_options,
    check_int,
    check_seconds,
    config_values,
    writable_dir,
)
from dc_servo_friction.contract import EXIT_PLANT_FAULT, plant_fault_in
from dc_servo_friction.core.limits import check_memory
from dc_servo_friction.core.names import LAYOUTS, STORAGES, TIMING_MODES
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.domainlock import DomainInUseError, claim
from dc_servo_friction.system.plan import NODES, STOP_GRACE_S
from dc_servo_friction.system.servo import ServoSystem

#: The layout of a run unless ``--layout`` says otherwise (README: why).
DEFAULT_LAYOUT = "composed"
#: Exit code after Ctrl-C or SIGTERM (as a shell reports SIGINT).
EXIT_INTERRUPTED = 130
#: Largest ROS_DOMAIN_ID (Fast DDS's port mapping with the default participant ids).
MAX_DOMAIN_ID = 232
#: Largest SCHED_FIFO priority on Linux (0: off).
MAX_RT_PRIORITY = 99
#: Memory per sample of the largest process of a run [bytes]: the reference samples every loop node
#: keeps, and the analysis of the bag afterwards (a bound, rounded up).
RUN_BYTES_PER_SAMPLE = 512


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo run`."""
    add_config_options(parser)
    parser.add_argument(
        "--timing",
        choices=TIMING_MODES,
        default="lockstep",
        help="timing.mode of the nodes (default lockstep: deterministic, equals dc-servo simulate)",
    )
    parser.add_argument(
        "--layout",
        choices=LAYOUTS,
        default=DEFAULT_LAYOUT,
        help=f"composed: the loop nodes in one process (the container servo), the recorder in its own; "
        f"processes: one process per node (default {DEFAULT_LAYOUT})",
    )
    parser.add_argument("--out", metavar="DIR", help="run directory: bag, params.yaml, logs/ (default out/run-<time>)")
    parser.add_argument("--storage", choices=STORAGES, default="mcap", help="bag storage (default mcap)")
    parser.add_argument(
        "--domain-id",
        type=int,
        metavar="N",
        help=f"ROS_DOMAIN_ID 0..{MAX_DOMAIN_ID} (default: kept if set, else isolated)",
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


def _sigterm_as_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _default_out() -> Path:
    return Path("out") / ("run-" + _dt.datetime.now().strftime("%Y%m%d-%H%M%S"))


def _node_args(items: list[str]) -> dict[str, list[str]]:
    """``--node-arg NODE=ARG`` items -> node -> its extra ROS arguments."""
    extra: dict[str, list[str]] = {}
    for item in items:
        node, sep, arg = item.partition("=")
        if not sep or node not in NODES:
            raise CliError(f"--node-arg {item!r}: expected NODE=ARG with NODE one of {', '.join(NODES)}")
        extra.setdefault(node, []).append(arg)
    return extra


def _system(args: argparse.Namespace) -> ServoSystem:
    """The system the options describe (nothing started yet)."""
    env_domain = os.environ.get("ROS_DOMAIN_ID")
    domain = args.domain_id if args.domain_id is not None else (int(env_domain) if env_domain else None)
    try:
        return ServoSystem(
            timing=args.timing,
            nodes=[n for n in NODES if n != "recorder" or not args.no_recorder],
            out=Path(args.out) if args.out else _default_out(),
            values=config_values(args),
            storage=args.storage,
            domain_id=domain,
            rt_priority=args.rt_priority,
            node_args=_node_args(args.node_args),
            echo=args.verbose,
            layout=args.layout,
        )
    except (FileExistsError, ConfigError, ValueError) as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def _watch(system: ServoSystem, timeout: float, show: bool) -> list[tuple[str, int]]:
    """Wait until the reference is done; show its progress; return the nodes that failed (or a timeout)."""
    tty = sys.stderr.isatty()
    ref = system.process_of("reference")
    drive = system.process_of("drive")
    start = time.monotonic()
    last_shown = 0.0
    try:
        while not system.reference_done:
            failed = system.failures()
            if failed:
                return failed
            now = time.monotonic()
            if now - start > timeout:
                print(f"dc-servo run: timeout after {timeout:g} s", file=sys.stderr)
                return [("timeout", -1)]
            if show and ref is not None and ref.progress is not None and (tty or now - last_shown >= 5.0):
                last_shown = now
                t, total = ref.progress
                fraction = drive.in_time if drive is not None else None
                in_time = "" if fraction is None else f", {100 * fraction:5.1f} % in time (last second)"
                end = chr(13) if tty else chr(10)
                sys.stderr.write(f"dc-servo run: sim time {t:8.3f} / {total:.3f} s{in_time}{end}")
                sys.stderr.flush()
            time.sleep(0.05)
    finally:
        if show and tty:
            sys.stderr.write("\n")
    return []


def _report_failures(system: ServoSystem, failed: list[tuple[str, int]]) -> None:
    drive = system.process_of("drive")
    if drive is not None and dict(failed).get(drive.name) == EXIT_PLANT_FAULT:
        fault = plant_fault_in(drive.tail(200))
        if fault is not None:  # the one line that says it all
            print(f"dc-servo run: {fault}; run stopped, logs in {system.out}/logs/", file=sys.stderr)
            return
    gone: set[str] = set()
    for name, rc in failed:
        if name == "timeout":
            continue
        hosted = system.processes[name].nodes
        gone.update(hosted)
        what = f"node {name}" if hosted == (name,) else f"process {name} (nodes {', '.join(hosted)})"
        print(f"dc-servo run: {what} exited early with code {rc}", file=sys.stderr)
        tail = system.processes[name].tail()
        if tail:
            print(f"--- last lines of {system.processes[name].log_path} ---\n{tail}", file=sys.stderr)
    others = {n: rc for n, rc in system.codes.items() if n not in gone}
    print(f"dc-servo run: failed; exit codes {others}; logs in {system.out}/logs/", file=sys.stderr)
    if system.bag is not None and system.bag.exists():
        print(f"dc-servo run: bag kept: {system.bag}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the nodes on a domain of their own; exit 0 if every node exited 0 after the reference ended.

    130: interrupted, 1: failed. The domain is locked for the run (:mod:`dc_servo_friction.domainlock`):
    a domain the user chose that another run holds is refused at once; without a choice the first
    free one is taken.
    """
    check_int("--domain-id", args.domain_id, 0, MAX_DOMAIN_ID)
    check_int("--rt-priority", args.rt_priority, 0, MAX_RT_PRIORITY)
    check_seconds("--timeout", args.timeout)
    chosen = args.domain_id
    if chosen is None and os.environ.get("ROS_DOMAIN_ID"):
        text = os.environ["ROS_DOMAIN_ID"]
        if not text.isdigit():
            raise CliError(f"ROS_DOMAIN_ID={text!r}: expected an integer 0 to {MAX_DOMAIN_ID}")
        chosen = int(text)
        check_int("ROS_DOMAIN_ID", chosen, 0, MAX_DOMAIN_ID)
    try:
        lock = claim(chosen, NODES, out=str(args.out or ""))
    except DomainInUseError as exc:
        raise CliError(str(exc)) from None
    try:
        args.domain_id = lock.domain
        return _run(args)
    finally:
        lock.release()


def _run(args: argparse.Namespace) -> int:
    system = _system(args)
    config = system.config
    try:
        check_memory(config, RUN_BYTES_PER_SAMPLE, "the reference samples of the nodes and the bag's analysis")
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    writable_dir(system.out, "--out")
    timeout = args.timeout if args.timeout else system.default_timeout_s()
    print(
        f"dc-servo run: {args.timing}, {config.compensation.mode} on {config.reference.name}, "
        f"{system.sim_duration_s:g} s, ROS_DOMAIN_ID={system.domain_id}, out {system.out}/",
        file=sys.stderr,
    )
    previous_term = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    # Ctrl-C and `kill -INT` stop the run even where SIGINT came ignored (a background job of a
    # non-interactive shell, or a parent that ignores it): Python then installs no handler itself.
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    start = time.monotonic()
    failed: list[tuple[str, int]] = []
    interrupted = False
    try:
        system.start()
        failed = _watch(system, timeout, show=not args.quiet)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        # A second Ctrl-C or SIGTERM must not cut the stop short: the nodes would then get SIGTERM all
        # at once from the kernel (PR_SET_PDEATHSIG). Every step is bounded by the timeouts.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if failed or interrupted:
            system.stop(failed=True, grace_s=STOP_GRACE_S if interrupted else None)
        else:
            system.stop()
        signal.signal(signal.SIGTERM, previous_term)
        signal.signal(signal.SIGINT, previous_int)
    codes = system.codes
    if interrupted:
        print(f"dc-servo run: interrupted; nodes stopped; exit codes {codes}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if failed:
        _report_failures(system, failed)
        return 1
    wall = time.monotonic() - start
    print(f"dc-servo run: reference done after {wall:.1f} s wall; exit codes {codes}", file=sys.stderr)
    bad = {n: rc for n, rc in codes.items() if rc != 0}
    if bad:
        print(f"dc-servo run: nodes did not stop cleanly: {bad}; logs in {system.out}/logs/", file=sys.stderr)
        return 1
    if system.bag is None:
        print(f"logs: {system.out}/logs/ (no recorder: no bag)")
        return 0
    try:
        return analyze_and_report([str(system.bag)], quiet=True)
    except CliError as exc:
        print(f"dc-servo run: cannot analyse {system.bag}: {exc}", file=sys.stderr)
        return 1
