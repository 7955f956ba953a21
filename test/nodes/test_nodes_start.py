"""Each executable starts (alone, it waits for its peers and says so) and answers SIGINT with exit 0.

Run from this venv's console scripts, and from the pip and colcon installs of test/conftest.py
(``pip_prefix``, ``colcon_install``) when those fixtures exist.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import NODE_EXES, no_traceback, wait_until

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env

CONFIG = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"
EXES = (*NODE_EXES, "recorder")


def _start_all_and_sigint(commands: dict[str, list[str]], env: dict[str, str], tmp: Path) -> None:
    """Start every executable at once, each alone in a domain of its own; then SIGINT them."""
    procs = {}
    for exe, cmd in commands.items():
        env = {**env, "ROS_DOMAIN_ID": str(fresh_domain())}
        extra = ["-p", f"recorder.output:={tmp / 'bag'}"] if exe == "recorder" else []
        err = (tmp / f"{exe}.err").open("wb")
        out = (tmp / f"{exe}.out").open("wb")
        args = [*cmd, "--ros-args", "--params-file", str(CONFIG), "-p", "timing.peer_log_period:=0.5", *extra]
        procs[exe] = subprocess.Popen(args, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL)

    def text(exe: str) -> str:
        return (tmp / f"{exe}.err").read_text(errors="replace") + (tmp / f"{exe}.out").read_text(errors="replace")

    try:
        for exe in commands:
            if exe == "recorder":
                wait_until(lambda: "recorder" in text("recorder") or procs["recorder"].poll() is not None, 60.0, exe)
            else:
                wait_until(lambda e=exe: "waiting for" in text(e) or procs[e].poll() is not None, 60.0, exe)
            assert procs[exe].poll() is None, f"{exe} exited early:\n{text(exe)}"
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {exe: p.wait(timeout=20.0) for exe, p in procs.items()}
    assert codes == dict.fromkeys(commands, 0), {e: text(e)[-1500:] for e, c in codes.items() if c}
    for exe in commands:
        assert no_traceback(text(exe)), text(exe)


def _env() -> dict[str, str]:
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_venv_executables_start_and_stop_on_sigint(tmp_path: Path) -> None:
    from dc_servo_friction.system.plan import node_command

    _start_all_and_sigint({exe: node_command(exe) for exe in EXES}, _env(), tmp_path)


@pytest.mark.parametrize("install", ["pip_prefix", "colcon_install"])
def test_installed_executables_start_and_stop_on_sigint(
    request: pytest.FixtureRequest, tmp_path: Path, install: str
) -> None:
    try:
        inst = request.getfixturevalue(install)
    except pytest.FixtureLookupError:
        pytest.skip(f"no {install} fixture in test/conftest.py")
    env = dict(inst.env)
    env.update({k: v for k, v in _env().items() if k.startswith("ROS_") or k == "PYTHONUNBUFFERED"})
    _start_all_and_sigint({exe: [str(inst.executable(exe))] for exe in NODE_EXES}, env, tmp_path)
