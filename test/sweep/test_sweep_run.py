"""`dc-servo sweep` end to end: rows per run, resume, a killed sweep, backends giving the same rows bit for bit.

Runs use a 0.3 s piece of the paper reference so the whole module stays short; the engine is the same.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dc_servo_friction.cli.main import main
from dc_servo_friction.sweep.driver import run_sweep
from dc_servo_friction.sweep.row import TIMING_COLUMNS
from dc_servo_friction.sweep.spec import build
from dc_servo_friction.sweep.table import read

SHORT = ["--duration", "0.3", "--quiet"]
GRID = ["--grid", "drive.R_A=1.6:2.4:2", "--grid", "friction.Fs=0.02,0.025,0.03,0.035"]
MODES = ["--compare", "none,inverse_model"]


def rows_of(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def comparable(rows: list[dict[str, str]]) -> dict[str, dict[str, str]]:
    """Rows by run id without the columns that depend on the machine and the moment (text, so bit for bit)."""
    return {r["run_id"]: {k: v for k, v in r.items() if k not in (*TIMING_COLUMNS, "engine_backend")} for r in rows}


@pytest.fixture(scope="module")
def pool_table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pool") / "sweep.csv"
    assert main(["sweep", *GRID, *MODES, *SHORT, "--workers", "2", "--out", str(out)]) == 0
    return out


def test_grid_sweep_writes_one_row_per_point_and_mode(pool_table: Path) -> None:
    rows = rows_of(pool_table)
    assert len(rows) == 16
    assert sorted({r["mode"] for r in rows}) == ["inverse_model", "none"]
    points = {(r["drive.R_A"], r["friction.Fs"]) for r in rows}
    assert len(points) == 8
    assert len({r["run_id"] for r in rows}) == 16
    # every metric of `simulate --json` is a column, and pandas reads the table directly
    from dc_servo_friction.sweep.row import result_row

    frame = read(pool_table)
    assert frame.shape == (16, len(rows[0]))
    for key in ("rms_error_rad", "max_error_rad", "realtime_factor", "kp_v_per_rad", "sim_time_s"):
        assert key in frame.columns
    assert frame["sim_time_s"].max() == pytest.approx(0.301, abs=2e-3)
    assert (frame["rms_error_rad"] > 0).all()
    assert result_row.__module__ == "dc_servo_friction.sweep.row"
    summary = json.loads(pool_table.with_suffix(".summary.json").read_text())
    assert summary["runs"] == 16
    assert summary["ran"] == 16
    assert summary["modes"]["none"]["runs"] == 8
    assert summary["modes"]["inverse_model"]["ratio_vs_none"]["count"] == 8


def test_rerun_skips_every_finished_run(pool_table: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = pool_table.read_bytes()
    assert main(["sweep", *GRID, *MODES, *SHORT, "--workers", "2", "--out", str(pool_table)]) == 0
    assert pool_table.read_bytes() == before
    assert "0 runs done, 16 skipped" in capsys.readouterr().out


def test_inline_rows_equal_pool_rows_bit_for_bit(pool_table: Path, tmp_path: Path) -> None:
    out = tmp_path / "inline.csv"
    assert main(["sweep", *GRID, *MODES, *SHORT, "--workers", "1", "--out", str(out)]) == 0
    assert comparable(rows_of(out)) == comparable(rows_of(pool_table))


def test_dask_local_cluster_rows_equal_pool_rows_bit_for_bit(pool_table: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        out = tmp_path / "dask.csv"
        assert main(["sweep", *GRID, *MODES, *SHORT, "--scheduler", address, "--out", str(out)]) == 0
    rows = rows_of(out)
    assert len(rows) == 16
    assert comparable(rows) == comparable(rows_of(pool_table))
    summary = json.loads(out.with_suffix(".summary.json").read_text())
    assert summary["backend"] == f"dask:{address}"


def test_a_torn_last_row_is_dropped_and_run_again(pool_table: Path, tmp_path: Path) -> None:
    out = tmp_path / "torn.csv"
    lines = pool_table.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:10]) + lines[10][:25])  # header + 9 rows + a torn one
    spec = build(GRID[1::2], [], n=None, seed=0, modes=["none", "inverse_model"], base={"reference.duration": 0.3})
    result = run_sweep(spec, out, workers=1, progress=False)
    assert (result.skipped, result.ran) == (9, 7)
    assert comparable(rows_of(out)) == comparable(rows_of(pool_table))


def test_a_killed_sweep_resumes_without_losing_finished_runs(tmp_path: Path) -> None:
    out = tmp_path / "killed.csv"
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "sweep", "--sample", "friction.Fs=uniform:0.02:0.04"]
    # Enough runs that the kill lands mid-way however fast the runs are.
    cmd += ["--n", "200", "--seed", "3", "--duration", "0.3", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 240.0
        while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 4):
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    done_before = rows_of(out)
    assert 3 <= len(done_before) < 200, "the sweep was not killed mid-way"
    assert main(["sweep", *cmd[cmd.index("--sample") :]]) == 0
    rows = rows_of(out)
    assert len(rows) == 200
    assert len({r["run_id"] for r in rows}) == 200
    assert rows[: len(done_before)] == done_before


def test_progress_line_has_an_eta(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.csv"
    assert (
        main(["sweep", "--grid", "friction.Fs=0.02,0.03", "--duration", "0.2", "--workers", "1", "--out", str(out)])
        == 0
    )
    err = capsys.readouterr().err
    assert "sweep: 2/2 runs (0 skipped)" in err
    assert "ETA" in err


def test_plots_heat_map_distribution_and_ratio(tmp_path: Path) -> None:
    out = tmp_path / "g.csv"
    plots = tmp_path / "plots"
    args = ["--grid", "drive.R_A=2.0,2.4", "--grid", "friction.Fs=0.02,0.03", *MODES, "--duration", "0.2", "--quiet"]
    assert main(["sweep", *args, "--workers", "1", "--out", str(out), "--plot", str(plots)]) == 0
    names = {p.name for p in plots.iterdir()}
    assert {"heat_none.png", "heat_inverse_model.png", "heat_ratio_inverse_model.png", "ratio.png"} <= names
    out2 = tmp_path / "s.csv"
    plots2 = tmp_path / "plots2"
    args2 = ["--sample", "friction.Fs=uniform:0.02:0.04", "--n", "4", *MODES, "--duration", "0.2", "--quiet"]
    assert main(["sweep", *args2, "--workers", "1", "--out", str(out2), "--plot", str(plots2)]) == 0
    assert {"distribution.png", "sample_friction_Fs.png", "ratio.png"} <= {p.name for p in plots2.iterdir()}
    summary = json.loads(out2.with_suffix(".summary.json").read_text())
    assert len(summary["plots"]) == len(list(plots2.iterdir()))


BAD_CLI = [
    (["--grid", "drive.R_A=1:2:1"], "--grid 'drive.R_A=1:2:1': COUNT = '1' must be an integer >= 2"),
    (["--grid", "drive.RA=1,2"], "unknown parameter 'drive.RA'"),
    (["--sample", "friction.Fs=uniform:0.04:0.02", "--n", "3"], "expected LOW < HIGH"),
    (["--sample", "friction.Fs=uniform:0.02:0.04"], "--sample needs --n >= 1"),
    ([], "nothing to sweep"),
    (["--grid", "drive.R_A=1,2", "--compare", "none,inverse"], "--compare: unknown mode 'inverse'"),
    (["--grid", "drive.R_A=1,2", "--compare", "none,none"], "a mode is repeated"),
    (["--grid", "drive.R_A=1,2", "--workers", "0"], "--workers = 0: expected an integer >= 1"),
    (["--grid", "drive.R_A=1,2", "--scheduler", "127.0.0.1:8786"], "expected tcp://HOST:PORT"),
    (["--grid", "friction.Fc=0.02,0.05"], "point 1 (friction.Fc=0.05)"),
    (["--grid", "drive.R_A=1,2", "--set", "drive.R_A=-1"], "drive.R_A = -1.0 is out of range"),
]


@pytest.mark.parametrize(("args", "message"), BAD_CLI)
def test_bad_options_exit_2_with_one_line(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bad.csv"
    assert main(["sweep", *args, "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_a_table_of_another_sweep_is_refused(
    pool_table: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.csv"
    other.write_bytes(pool_table.read_bytes())
    assert main(["sweep", "--grid", "friction.Fs=0.02,0.03", "--quiet", "--out", str(other)]) == 2
    assert "holds another sweep" in capsys.readouterr().err


def test_the_table_reads_back_bit_for_bit(tmp_path: Path) -> None:
    import numpy as np

    from dc_servo_friction.sweep.table import RunTable

    values = np.random.default_rng(0).standard_normal(500) * 10.0 ** np.random.default_rng(1).integers(-12, 12, 500)
    table = RunTable(tmp_path / "t.csv")
    table.append([{"run_id": f"r{j}", "x": float(v), "flag": bool(j % 2), "none": None} for j, v in enumerate(values)])
    frame = read(tmp_path / "t.csv")
    assert frame["x"].to_numpy().tobytes() == values.tobytes()
    assert RunTable(tmp_path / "t.csv").done == {f"r{j}" for j in range(500)}
