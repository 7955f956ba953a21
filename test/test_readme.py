"""Every shell command of the README's usage sections still works.

The fenced ``sh`` blocks under ``## Usage`` (and its ``###`` subsections) run in README order, each as one
bash script (``set -euo pipefail``), in one temporary directory, so what a command writes (``out/...``)
lands there and a later block reads what an earlier one wrote. The conventions (docs/testing.md):

* Durations: the temporary directory has a ``.venv`` of its own whose ``bin/activate`` puts a wrapper
  ``dc-servo`` first on ``PATH``; the wrapper appends ``--duration $README_TEST_DURATION`` (seconds,
  default 1) to every ``dc-servo simulate`` and ``dc-servo run``. argparse keeps the last value given, so
  the README's own ``--duration`` is overridden and the README is never edited for the test.
* A block whose every command starts with ``ros2`` is skipped where ``ros2`` is not on ``PATH``; a block
  that mixes ``ros2`` commands with others fails, so that the convention stays checkable.
* Each block runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in a ROS domain of its own, in a
  process group of its own that the test ends when the block is done.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from nodes_support import fresh_domain

from dc_servo_friction.rosenv import ros_env

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
#: The level-2 heading whose section (with its subsections) holds the usage commands.
USAGE_HEADING = "## Usage"
#: Seconds a `dc-servo simulate` or `dc-servo run` of the README runs for in this test.
DURATION_S = os.environ.get("README_TEST_DURATION", "1")
#: Seconds one block may take on a loaded 2-core machine.
BLOCK_TIMEOUT_S = 900.0
#: Subcommands that take ``--duration`` and get the short one.
TIMED = ("simulate", "run", "sweep")


@dataclass(frozen=True)
class Block:
    """One fenced ``sh`` block of the usage sections."""

    heading: str
    """The nearest heading above the block."""
    line: int
    """README line number of the opening fence."""
    script: str
    """The block's text."""

    @property
    def commands(self) -> list[str]:
        """The block's command lines (blank lines and comment lines dropped)."""
        lines = (line.strip() for line in self.script.splitlines())
        return [line for line in lines if line and not line.startswith("#")]


def usage_blocks(text: str) -> list[Block]:
    """Return the ``sh`` blocks of the usage section of a README, in order."""
    blocks: list[Block] = []
    in_usage, heading, fence, body = False, "", 0, list[str]()
    for number, line in enumerate(text.splitlines(), start=1):
        if fence:
            if line.startswith("```"):
                blocks.append(Block(heading, fence, "\n".join(body) + "\n"))
                fence, body = 0, []
            else:
                body.append(line)
            continue
        if re.match(r"#{1,2} ", line):
            in_usage = line.strip() == USAGE_HEADING
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        if in_usage and line.strip() == "```sh":
            fence = number
    return blocks


BLOCKS = usage_blocks(README.read_text(encoding="utf-8"))


def test_the_readme_has_usage_blocks() -> None:
    assert len(BLOCKS) >= 3, f"no `sh` blocks found under {USAGE_HEADING!r} in README.md"
    assert all(b.commands for b in BLOCKS)


def _workdir(root: Path) -> Path:
    """Make the block's working directory: config/ linked, and a .venv whose dc-servo shortens runs."""
    (root / "config").symlink_to(REPO / "config")
    venv_bin = Path(sys.prefix) / "bin"
    fake_bin = root / ".venv" / "bin"
    fake_bin.mkdir(parents=True)
    wrapper = fake_bin / "dc-servo"
    timed = "|".join(TIMED)
    wrapper.write_text(
        "#!/bin/bash\n"
        f'case "${{1:-}}" in {timed}) exec "{venv_bin}/dc-servo" "$@" --duration "{DURATION_S}";;\n'
        f'  *) exec "{venv_bin}/dc-servo" "$@";;\nesac\n',
        encoding="utf-8",
    )
    wrapper.chmod(0o755)
    (fake_bin / "activate").write_text(f'export PATH="{fake_bin}:{venv_bin}:$PATH"\n', encoding="utf-8")
    return root


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One directory for all blocks, so that later blocks read what earlier ones wrote."""
    return _workdir(tmp_path_factory.mktemp("readme"))


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: f"L{b.line} {b.heading}")
def test_readme_usage_block_runs(block: Block, workdir: Path) -> None:
    ros2 = [c.startswith("ros2") for c in block.commands]
    if any(ros2):
        assert all(ros2), f"README line {block.line}: a block mixes `ros2` commands with others"
        if shutil.which("ros2") is None:
            pytest.skip(f"README line {block.line}: `ros2` is not on PATH here")
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    env["PATH"] = f"{workdir / '.venv' / 'bin'}:{env.get('PATH', '')}"
    env["PYTHONUNBUFFERED"] = "1"
    script = f"set -euo pipefail\n{block.script}"
    log = workdir / f"block-L{block.line}.log"
    with log.open("wb") as out:
        # A file, not a pipe: a background command left running must not keep the test waiting for EOF.
        proc = subprocess.Popen(
            ["bash", "-c", script],
            cwd=workdir,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            code = proc.wait(timeout=BLOCK_TIMEOUT_S)
        finally:
            _end_group(proc)
    output = log.read_text(errors="replace")
    assert code == 0, f"README line {block.line} ({block.heading}) exited {code}:\n{output[-6000:]}"


def _end_group(proc: subprocess.Popen[bytes]) -> None:
    """End what is left of the block's process group: SIGINT, then SIGKILL if it is still there after 10 s."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if proc.poll() is not None and not _group_alive(proc.pid):
                return
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.1)
            if proc.returncode is not None:
                time.sleep(0.1)  # the leader is gone; give the rest of the group time to exit


def _group_alive(pgid: int) -> bool:
    """Whether any process of group ``pgid`` is left."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
