"""`make bench`: write BENCHMARKS.md (and the figures it references) from scratch.

Sections: offline tables (benchmarks/bench_offline.py), the paper's figures made by our own tools
(`dc-servo simulate --out` + `dc-servo analyze --plot`), the ROS system (benchmarks/bench_ros.py).
Each table is headed by the command that made it, the machine and the date. Takes several minutes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"


def machine() -> str:
    """One line describing this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}, {platform.system()} {platform.release()}"
    )


def run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """Run a command from the repo root, echoing it; raise on failure."""
    print("[bench] $", " ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.run(cmd, cwd=ROOT, check=True, text=True, capture_output=True, timeout=timeout)


def figures(python: str) -> str:
    """Make Fig. 2 / Fig. 3 style plots of the paper reference with our tools."""
    out = ROOT / "out" / "bench-figures"
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(FIGURES, ignore_errors=True)
    FIGURES.mkdir(parents=True, exist_ok=True)
    sim = [
        python,
        "-m",
        "dc_servo_friction.cli.main",
        "simulate",
        "--compare",
        "none,inverse_model",
        "--quiet",
        "--out",
        str(out),
    ]
    run(sim, 600)
    ana = [
        python,
        "-m",
        "dc_servo_friction.cli.main",
        "analyze",
        str(out / "paper_none"),
        str(out / "paper_inverse_model"),
        "--plot",
        str(FIGURES),
    ]
    res = run(ana, 600)
    pngs = sorted(p.name for p in FIGURES.glob("*.png"))
    body = "\n".join(f"![{name}](docs/figures/{name})" for name in pngs)
    return (
        "### Figures (paper reference, none vs the default compensation)\n\n"
        "`dc-servo simulate --compare none,inverse_model --out out/bench-figures && "
        "dc-servo analyze out/bench-figures/paper_none out/bench-figures/paper_inverse_model --plot docs/figures`\n\n"
        f"```\n{res.stdout.strip()}\n```\n\n{body}\n"
    )


def main(argv: list[str] | None = None) -> int:
    """Write BENCHMARKS.md."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ros-duration", type=float, default=30.0, help="seconds per real-time ROS run (default 30)")
    parser.add_argument("--skip-ros", action="store_true", help="offline sections only")
    args = parser.parse_args(argv)
    python = sys.executable
    started = time.perf_counter()
    header = (
        "# Benchmarks\n\n"
        f"Written by `make bench` (`python benchmarks/run_all.py`) on {dt.date.today().isoformat()}; "
        f"machine: {machine()}. The machine is shared and noisy: wall-time figures are medians of one run of "
        "this script; offline and lock-step error figures are deterministic.\n"
    )
    parts = [header]
    md = ROOT / "out" / "bench-offline.md"
    md.parent.mkdir(parents=True, exist_ok=True)
    run(
        [
            python,
            "benchmarks/bench_offline.py",
            "--markdown",
            str(md),
            "--json",
            str(ROOT / "out" / "bench-offline.json"),
        ],
        1800,
    )
    parts.append("## Offline engine\n\n" + md.read_text(encoding="utf-8"))
    parts.append(figures(python))
    ros = ROOT / "benchmarks" / "bench_ros.py"
    if not args.skip_ros and ros.exists():
        ros_md = ROOT / "out" / "bench-ros.md"
        run(
            [python, str(ros), "--duration", f"{args.ros_duration:g}", "--repeats", "3", "--markdown", str(ros_md)],
            3600,
        )
        parts.append(
            f"## 4. The ROS system\n\n`python benchmarks/bench_ros.py --duration {args.ros_duration:g} --repeats 3`\n\n"
            + ros_md.read_text(encoding="utf-8")
        )
    parts.append(f"\n_Total time of `make bench`: {time.perf_counter() - started:.0f} s._\n")
    (ROOT / "BENCHMARKS.md").write_text("\n".join(parts), encoding="utf-8")
    print(f"[bench] wrote {ROOT / 'BENCHMARKS.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
