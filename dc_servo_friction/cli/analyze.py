"""`dc-servo analyze BAG [BAG ...]`: metrics, comparison table and plots of recorded runs.

Works on bags of the ROS recorder and of `dc-servo simulate --out` alike; each BAG may also be the
run directory of `dc-servo run --out DIR` or the output directory of `dc-servo simulate --out DIR`
(every bag in it), as :func:`dc_servo_friction.bag.reader.resolve_bags` finds them. ``--json``
writes strict JSON: a value that is not a finite number (no baseline, no samples) is ``null``. The logic lives in
:mod:`dc_servo_friction.analysis.report` and :mod:`dc_servo_friction.analysis.plots` so that
`dc-servo run` prints the same analysis. Bad input (missing path, not a bag, a bag without the
contract topics, a truncated bag without ``--allow-truncated``) is one error line and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dc_servo_friction.cli.common import CliError, Progress

#: Help of the BAG argument of every command that reads a bag.
BAG_HELP = (
    "bag directory, its .mcap / .db3 file, or the directory of `dc-servo run --out DIR` (bag in DIR/bag/)"
    " or of `dc-servo simulate --out DIR`"
)


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo analyze`."""
    parser.add_argument("bags", nargs="+", metavar="BAG", help=BAG_HELP + " (every bag in it)")
    parser.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR (created if missing)")
    parser.add_argument(
        "--json",
        metavar="FILE",
        help="write the per-bag metrics and loop statistics to FILE as strict JSON (null where a value is "
        "not a finite number, e.g. no `none` bag to compare with)",
    )
    parser.add_argument(
        "--allow-truncated", action="store_true", help="analyse what an unfinished (killed) recording holds"
    )
    parser.add_argument("--namespace", metavar="NS", help="namespace of the contract topics (default: the only one)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def analyze_and_report(
    bags: list[str],
    plot_dir: str | None = None,
    json_file: str | None = None,
    *,
    allow_truncated: bool = False,
    namespace: str | None = None,
    quiet: bool = False,
) -> int:
    """Analyse bags, print the report, write plots and JSON; the body of `dc-servo analyze`.

    Raises:
        CliError: A bag cannot be read or an output cannot be written (exit 2).
    """
    from dc_servo_friction import strictjson
    from dc_servo_friction.analysis.report import analyze_bags, format_report
    from dc_servo_friction.bag.errors import BagError

    bars: dict[str, Progress] = {}

    def progress(bag: str, fraction: float) -> None:
        bar = bars.setdefault(bag, Progress(f"reading {bag}", enabled=False if quiet else None))
        bar(fraction)

    try:
        reports, runs = analyze_bags(bags, allow_truncated=allow_truncated, namespace=namespace, progress=progress)
    except BagError as exc:
        raise CliError(str(exc)) from None
    print(format_report(reports))
    if json_file:
        doc = {"bags": [r.as_dict() for r in reports]}
        try:
            Path(json_file).write_text(strictjson.dumps(doc, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CliError(f"{json_file}: cannot write: {exc.strerror or exc}") from None
    if plot_dir:
        from dc_servo_friction.analysis.plots import write_plots

        try:
            files = write_plots(runs, reports, Path(plot_dir))
        except OSError as exc:
            raise CliError(f"{plot_dir}: cannot write plots: {exc.strerror or exc}") from None
        print(f"plots: {', '.join(str(f) for f in files)}")
    if any(r.truncated for r in reports):
        print("dc-servo analyze: warning: truncated bag(s) analysed up to the cut", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    """Analyse the bags; exit 0, or 2 on bad input."""
    return analyze_and_report(
        args.bags,
        args.plot,
        args.json,
        allow_truncated=args.allow_truncated,
        namespace=args.namespace,
        quiet=args.quiet,
    )
