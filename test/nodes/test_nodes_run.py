"""`dc-servo run`, both layouts: end to end, an early exit named, Ctrl-C, a killed supervisor."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import NODE_EXES

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.core.names import COMPOSABLE_NODES, LAYOUTS, NODE_NAMES
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env


def _dc_servo(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "run", *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=False)


#: The log file of each node's process, by layout.
LOGS = {
    "processes": {n: n for n in NODE_NAMES},
    "composed": {n: "servo" if n in COMPOSABLE_NODES else n for n in NODE_NAMES},
}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_run_lockstep_end_to_end(tmp_path: Path, layout: str) -> None:
    out = tmp_path / "run"
    res = _dc_servo("--duration", "0.3", "--out", str(out), "--quiet", "--layout", layout)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "reference done" in res.stderr
    assert sorted(p.stem for p in (out / "logs").glob("*.log")) == sorted(set(LOGS[layout].values()))
    for node in NODE_EXES:
        log = (out / "logs" / f"{LOGS[layout][node]}.log").read_text()
        assert "Traceback" not in log
    assert (out / "params.yaml").is_file()
    if (out / "logs" / "recorder.log").exists():
        assert (out / "bag").exists()
        assert "tracking error" in res.stdout, res.stdout


@pytest.mark.parametrize(
    ("layout", "said"),
    [
        ("processes", "node controller exited early with code 2"),
        # In one process the argument reaches every hosted node: the drive, built first, refuses it.
        ("composed", "process servo (nodes drive, controller, model, reference) exited early with code 2"),
    ],
)
def test_run_reports_a_node_that_exits_early(tmp_path: Path, layout: str, said: str) -> None:
    out = tmp_path / "run"
    res = _dc_servo(
        "--duration",
        "5",
        "--out",
        str(out),
        "--quiet",
        "--layout",
        layout,
        "--node-arg",
        "controller=-p",
        "--node-arg",
        "controller=drive.R_A:=-1.0",
    )
    assert res.returncode == 1, res.stderr
    assert said in res.stderr
    assert "drive.R_A" in res.stderr  # the tail of its log
    assert "Traceback" not in res.stderr


def _children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


#: Exec argv[1:] with SIGINT ignored.
IGNORING_SIGINT = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"
)


def _start_long_run(out: Path, layout: str) -> tuple[subprocess.Popen[str], list[int]]:
    """`dc-servo run` as a terminal job (its own session and group); wait until the drive runs.

    Started with SIGINT ignored, as a background job of a non-interactive shell is: it still stops on SIGINT.
    """
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    run = [sys.executable, "-m", "dc_servo_friction.cli.main", "run", "--duration", "60", "--out", str(out), "--quiet"]
    run += ["--layout", layout]
    # An ignored signal stays ignored across exec.
    cmd = [sys.executable, "-c", IGNORING_SIGINT, *run]
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    drive_log = out / "logs" / f"{LOGS[layout]['drive']}.log"
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline and proc.poll() is None:
        if drive_log.is_file() and DRIVE_STARTED in drive_log.read_text(errors="replace"):
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()[1][-3000:]
    assert DRIVE_STARTED in drive_log.read_text(errors="replace")
    children = _children(proc.pid)
    assert len(children) == len(set(LOGS[layout].values())), children
    return proc, children


@pytest.mark.parametrize("layout", LAYOUTS)
def test_ctrl_c_reaches_the_supervisor_only_and_every_node_exits_0(tmp_path: Path, layout: str) -> None:
    out = tmp_path / "run"
    proc, children = _start_long_run(out, layout)
    try:
        # The nodes run in a process group of their own: the terminal's SIGINT to the job's group
        # reaches dc-servo run only, which stops them one at a time (dc_servo_friction.system.stop).
        assert all(os.getpgid(c) != os.getpgid(proc.pid) for c in children)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted; nodes stopped; exit codes" in err
    codes = ast.literal_eval(err.split("exit codes ", 1)[1].splitlines()[0])
    assert codes == dict.fromkeys(NODE_NAMES, 0), err[-3000:]
    for node in codes:
        log = (out / "logs" / f"{LOGS[layout][node]}.log").read_text(errors="replace")
        assert "Traceback" not in log, log[-2000:]


def test_nodes_end_when_the_supervisor_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc, children = _start_long_run(out, "composed")  # the default; each node process asks the same of the kernel
    mcap = out / "bag" / "bag.mcap"
    deadline = time.monotonic() + 30.0  # until the recorder has written samples
    while time.monotonic() < deadline and not (mcap.is_file() and mcap.stat().st_size > 100_000):
        time.sleep(0.1)
    proc.kill()  # SIGKILL: no chance to stop its nodes
    proc.wait(timeout=10.0)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and any(_alive(c) for c in children):
        time.sleep(0.1)
    alive = [c for c in children if _alive(c)]
    for c in alive:  # only our own processes, by PID
        os.kill(c, signal.SIGKILL)
    assert not alive, f"nodes still running after their supervisor died: {alive}"
    # Each got SIGTERM from the kernel (PR_SET_PDEATHSIG) and shut down as on SIGINT: the recorder
    # closed its bag (its log went with the supervisor's pipe, the bag did not).
    if (out / "bag").exists():
        run = read_bag(out / "bag")  # raises on a truncated bag
        assert run.counts["drive/state"] > 0, run.counts
