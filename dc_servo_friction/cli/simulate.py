"""`dc-servo simulate`: the offline engine from the command line.

Runs drive + no-load model + controller in one process with the ROS system's sampling and hold
semantics, prints the metrics, and with ``--out`` writes each run as a bag in the recorder's
layout so `dc-servo analyze` and `dc-servo replay` work on it. ``--fault KIND@T:D`` runs the
real-time drive's command path with faults injected (:mod:`dc_servo_friction.core.faults`) and adds
the post-fault metrics to each row.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from dc_servo_friction import strictjson
from dc_servo_friction.analysis.metrics import CHATTER_LIMIT_V, is_chattering, ratio_vs_none
from dc_servo_friction.cli.common import (
    CliError,
    Progress,
    add_config_options,
    config_values,
    writable_dir,
    writable_file,
)
from dc_servo_friction.core.controller import MODES
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.faults import Fault, parse_fault, post_fault_metrics, simulate_faults
from dc_servo_friction.core.limits import check_memory
from dc_servo_friction.core.names import FAULT_KINDS, STORAGES
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import SCALES
from dc_servo_friction.core.schema import ConfigError, resolve
from dc_servo_friction.sweep.row import result_row

#: Memory of one simulated sample while it is recorded [bytes]: the loop's row of Python floats,
#: then the signal arrays (a bound, rounded up).
SIMULATE_BYTES_PER_SAMPLE = 1024


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo simulate`."""
    add_config_options(parser)
    parser.epilog = (
        "--reference scales runs the paper shape at amplitudes " + ", ".join(f"{a:g}" for a in SCALES) + " rad."
    )
    parser.add_argument(
        "--compare",
        nargs="?",
        const=",".join(MODES),
        metavar="MODES",
        help="run several compensation modes (comma list; default all) on the same reference, one table",
    )
    parser.add_argument("--out", metavar="DIR", help="write one bag per run into DIR (refused if a bag exists)")
    parser.add_argument("--storage", choices=STORAGES, default="mcap", help="bag storage (default mcap)")
    parser.add_argument("--json", metavar="FILE", help="write the metrics, one object per run, to FILE")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument(
        "--fault",
        metavar="KIND@T:D",
        action="append",
        default=[],
        help="inject a fault from T for D seconds: " + ", ".join(FAULT_KINDS) + " (delay@T:D:L: L s late); "
        "the real-time drive's hold, timeout and safe state apply (repeatable)",
    )


def compare_modes(text: str | None, default: str) -> list[str]:
    """The modes of ``--compare`` (a comma list; ``default`` without it); an unknown mode is a CliError."""
    modes = [m.strip() for m in text.split(",")] if text else [default]
    for mode in modes:
        if mode not in MODES:
            raise CliError(f"--compare: unknown mode {mode!r}: expected one of {', '.join(MODES)}")
    return modes


def _table(rows: list[dict[str, object]]) -> str:
    base: dict[tuple[object, object], float] = {}
    for r in rows:
        if r["mode"] == "none":
            base[(r["reference"], r["amplitude_rad"])] = float(r["rms_error_rad"])  # type: ignore[arg-type]
    head = (
        f"{'reference':<14} {'A [rad]':>8} {'mode':<18} {'Kp [V/rad]':>10} {'RMS e [rad]':>12} "
        f"{'max e [rad]':>12} {'vs none':>8} {'du [V]':>8} {'stuck':>6} {'sat':>6} {'RTF':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        ref = base.get((r["reference"], r["amplitude_rad"]))
        rms = float(r["rms_error_rad"])  # type: ignore[arg-type]
        vs_none = ratio_vs_none(ref, rms) if ref is not None else float("nan")
        ratio = f"{vs_none:7.1f}x" if np.isfinite(vs_none) else "      -"
        kp = f"{float(r['kp_v_per_rad']):.4g}" + ("*" if r["kp_clamped"] else "")  # type: ignore[arg-type]
        du = float(r["voltage_chatter_v"])  # type: ignore[arg-type]
        chat = f"{du:.3f}" + ("!" if is_chattering(du) else " ")
        lines.append(
            f"{r['reference']!s:<14} {float(r['amplitude_rad']):>8.0e} {r['mode']!s:<18} {kp:>10} {rms:>12.3e} "  # type: ignore[arg-type]
            f"{float(r['max_error_rad']):>12.3e} {ratio:>8} {chat:>8} {float(r['stuck_fraction']):>6.1%} "  # type: ignore[arg-type]
            f"{float(r['saturated_fraction']):>6.1%} {float(r['realtime_factor']):>6.0f}x"  # type: ignore[arg-type]
        )
    if any(is_chattering(float(r["voltage_chatter_v"])) for r in rows):  # type: ignore[arg-type]
        lines.append(
            f"! chattering: RMS sample-to-sample voltage change du > {CHATTER_LIMIT_V:g} V (not a clean improvement)"
        )
    if any(r["kp_clamped"] for r in rows):
        lines.append(
            "* Kp clamped to the margin limit of the no-load loop or by the whole-loop guard (its notes above; "
            "control.stability_policy = clamp)"
        )
    return "\n".join(lines)


def _faults(args: argparse.Namespace) -> list[Fault]:
    """The parsed --fault options (one line, exit 2, for a bad one)."""
    try:
        return [parse_fault(text) for text in args.fault]
    except ValueError as exc:
        raise CliError(f"--fault: {exc}") from None


def run(args: argparse.Namespace) -> int:
    """Run the requested simulations; exit 0 unless a run produced non-finite signals."""
    scales = args.reference == "scales"
    if scales:
        args.reference = None
    values = config_values(args)
    base = Config.from_values(values)
    modes = compare_modes(args.compare, base.compensation.mode)
    amplitudes = list(SCALES) if scales else [base.reference.amplitude]
    label = "scales" if scales else base.reference.name
    faults = _faults(args)
    if faults and args.out:
        raise CliError("--fault: runs with faults are not written as bags (--out); use --json")
    timeout_s = float(resolve(values)["timing.command_timeout"])  # type: ignore[arg-type]
    try:
        check_memory(base, SIMULATE_BYTES_PER_SAMPLE, "the recorded signals")
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    out_dir = writable_dir(Path(args.out), "--out") if args.out else None
    if args.json:
        writable_file(Path(args.json), "--json")
    rows: list[dict[str, object]] = []
    diverged = False
    for amp in amplitudes:
        for mode in modes:
            try:
                cfg = replace(
                    base,
                    reference=replace(base.reference, amplitude=amp),
                    compensation=replace(base.compensation, mode=mode),
                )
            except ConfigError as exc:
                raise CliError(str(exc)) from None
            name = f"{label}_{amp:g}rad_{mode}" if scales else f"{label}_{mode}"
            progress = Progress(f"simulate {name}", enabled=False if args.quiet else None)
            try:
                if faults:
                    result = simulate_faults(cfg, faults, timeout_s, progress=progress)
                else:
                    result = simulate(cfg, progress=progress)
            except ConfigError as exc:
                raise CliError(str(exc)) from None
            row = result_row(result, label)
            row["loop_check"] = result.gain.loop.as_dict() if result.gain.loop is not None else None
            if faults:
                row["faults"] = result.meta["faults"]
                row.update(post_fault_metrics(result, faults))
            # Commands are NaN where a faulted controller did not answer: the plant decides divergence.
            physical = ("theta", "omega", "current") if faults else tuple(result.signals)
            if not all(bool(np.isfinite(result.signals[name]).all()) for name in physical):
                diverged = True
            if out_dir is not None:
                from dc_servo_friction.bag.errors import BagError
                from dc_servo_friction.bag.writer import write_result_bag

                bag_path = out_dir / name
                try:
                    write_result_bag(result, bag_path, storage=args.storage)
                except BagError as exc:
                    raise CliError(str(exc)) from None
                row["bag"] = str(bag_path)
            rows.append(row)
    print(
        f"gain schedule: {rows[0]['kp_v_per_rad']:.4g} V/rad at x_d = {amplitudes[0]:g} rad"
        if len(amplitudes) == 1
        else ""
    )
    for note in dict.fromkeys(str(r["guard_note"]) for r in rows if r["guard_note"]):
        print(note)
    print(_table(rows))
    if out_dir is not None:
        print(f"bags written to {out_dir}/")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(strictjson.dumps(rows, indent=2) + "\n", encoding="utf-8")
    if diverged:
        print("dc-servo simulate: a run produced non-finite errors (diverged)", file=sys.stderr)
        return 1
    return 0
