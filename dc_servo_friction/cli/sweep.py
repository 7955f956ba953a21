"""`dc-servo sweep`: the offline engine over grids and random samples of parameters, several modes per point.

Writes one CSV row per run (every swept value, the mode and every metric of `simulate --json`) and
resumes: a rerun with the same ``--out`` skips the runs the table holds. The library is
:mod:`dc_servo_friction.sweep`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dc_servo_friction import strictjson
from dc_servo_friction.cli.common import CliError, add_config_options, config_values
from dc_servo_friction.cli.simulate import compare_modes
from dc_servo_friction.core.params import Config


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo sweep`."""
    add_config_options(parser)
    parser.epilog = (
        "examples: --grid drive.R_A=1.6:2.4:5 (START:STOP:COUNT), --grid compensation.tau_q=0.25e-3,0.5e-3 "
        "(list), --sample friction.Fs=uniform:0.02:0.04 --sample drive.J=normal:2e-4:1e-5 --n 100 --seed 1; "
        "plant.friction.NAME (e.g. --grid plant.friction.vs=0.05) changes only the real drive's friction, "
        "not what lugre_feedforward and the reference take from friction.NAME"
    )
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=SPEC", help="a grid axis (repeatable)")
    parser.add_argument("--sample", action="append", default=[], metavar="KEY=DIST", help="a sampled key (repeatable)")
    parser.add_argument("--n", type=int, metavar="N", help="number of random draws of the --sample keys")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument(
        "--compare", metavar="MODES", help="compensation modes run at every point (comma list; default the config's)"
    )
    parser.add_argument("--out", metavar="CSV", required=True, help="the table (created, or resumed)")
    parser.add_argument("--json", metavar="FILE", help="write the summary here (default: CSV with .summary.json)")
    parser.add_argument("--plot", metavar="DIR", help="write the sweep's figures into DIR")
    backend = parser.add_mutually_exclusive_group()
    backend.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: every core)")
    backend.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    """Run the sweep; exit 0, or 1 if a run diverged."""
    from dc_servo_friction.sweep.driver import run_sweep
    from dc_servo_friction.sweep.spec import SweepError, build
    from dc_servo_friction.sweep.summary import summarize
    from dc_servo_friction.sweep.table import TableError, read

    values = config_values(args)
    base = Config.from_values(values)
    modes = compare_modes(args.compare, base.compensation.mode)
    if len(set(modes)) != len(modes):
        raise CliError(f"--compare {args.compare!r}: a mode is repeated")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers = {args.workers}: expected an integer >= 1")
    if args.scheduler is not None and not args.scheduler.startswith("tcp://"):
        raise CliError(f"--scheduler {args.scheduler!r}: expected tcp://HOST:PORT")
    out = Path(args.out)
    try:
        spec = build(args.grid, args.sample, n=args.n, seed=args.seed, modes=modes, base=values)
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    except (SweepError, TableError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:  # a scheduler that cannot be reached
        raise CliError(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc), code=1) from None
    frame = read(out)
    summary = summarize(frame, spec, result)
    if args.plot:
        from dc_servo_friction.sweep.plots import plot_sweep

        summary["plots"] = [str(p) for p in plot_sweep(frame, spec, Path(args.plot))]
    summary_path = Path(args.json) if args.json else out.with_suffix(".summary.json")
    summary_path.write_text(strictjson.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(
        f"{result.ran} runs done, {result.skipped} skipped ({result.total} in the sweep) on {result.backend}; "
        f"table {out}, summary {summary_path}"
    )
    return 1 if frame["diverged"].astype(bool).any() else 0
