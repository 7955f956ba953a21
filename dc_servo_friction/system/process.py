"""Node child processes: own process group, supervisor environment, line-buffered log files.

Each node runs in a process group of its own, so a Ctrl-C in the terminal reaches only the
supervisor (``dc-servo run``, a test, a script), which then stops the nodes in order
(:mod:`dc_servo_friction.system.stop`). The child's environment names the supervisor
(:data:`~dc_servo_friction.rosenv.SUPERVISOR_ENV`): a node whose parent is that process asks the
kernel for SIGTERM when the parent dies (``PR_SET_PDEATHSIG``), so no node outlives it. The
child writes its stdout (and its stderr, unless it has a file of its own) into a log file line by
line (``PYTHONUNBUFFERED=1``), so ``tail -f`` works while it runs; the last ``progress
<done>/<total>`` line is read from there.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from dc_servo_friction.contract import IN_TIME_LINE, TIMING_JSON, timing_reports_in
from dc_servo_friction.rosenv import SUPERVISOR_ENV

#: Exit code :meth:`NodeProcess.stop` reports for a process it had to SIGKILL after its timeout.
KILLED_AFTER_TIMEOUT = -9999
#: Start of the progress lines the reference node prints (``progress <sim s>/<total s>``).
PROGRESS = "progress "
#: How much of the end of a log [bytes] :attr:`NodeProcess.progress` reads (one line a second).
PROGRESS_TAIL_BYTES = 4096
#: Stdout lines kept in the log but not echoed to the terminal (machine-readable, once a second).
_QUIET = (PROGRESS.encode(), IN_TIME_LINE.encode())


class NodeProcess:
    """One node process whose output goes to a log file (stderr merged into it unless ``err_log``).

    Attributes:
        name: The process's name: its node's (its executable), or ``servo`` for the container.
        nodes: The nodes it hosts.
        proc: The process.
        log_path: The log of its stdout (and stderr when merged).
        err_path: The log of its stderr, or None when merged into :attr:`log_path`.
    """

    def __init__(  # noqa: PLR0917 - the few things a process needs
        self,
        name: str,
        cmd: Sequence[str],
        env: Mapping[str, str],
        log: Path,
        err_log: Path | None = None,
        echo: bool = False,
        nodes: Sequence[str] = (),
    ) -> None:
        """Start ``cmd`` with ``env`` in a process group of its own (its output copied to stderr too if ``echo``).

        The child writes into the log files itself (``PYTHONUNBUFFERED=1`` in ``env`` makes a
        Python node write each line as it goes); with ``echo`` its stdout goes through a pipe
        that a thread copies line by line into the log and, prefixed by ``name``, to stderr.
        """
        self.name = name
        self.nodes: tuple[str, ...] = tuple(nodes) or (name,)
        self.log_path = log
        self.err_path = err_log
        self._reader: threading.Thread | None = None
        files: list[IO[bytes]] = [log.open("wb")]
        if err_log is not None:
            files.append(err_log.open("wb"))
        try:
            self.proc: subprocess.Popen[bytes] = subprocess.Popen(
                list(cmd),
                env={**env, SUPERVISOR_ENV: str(os.getpid())},
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE if echo else files[0],
                stderr=files[1] if err_log is not None else subprocess.STDOUT,
                process_group=0,  # Ctrl-C reaches only the supervisor, which stops the nodes in order
            )
        finally:
            for f in files[1:] if echo else files:
                f.close()  # the child holds its own copy
        if echo:
            self._reader = threading.Thread(target=self._tee, args=(files[0],), name=f"log-{name}", daemon=True)
            self._reader.start()

    def _tee(self, log: IO[bytes]) -> None:
        assert self.proc.stdout is not None
        with log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()  # line by line: `tail -f` works
                if not line.startswith(_QUIET):
                    sys.stderr.write(f"[{self.name}] {line.decode(errors='replace')}")

    def _last_word(self, prefix: str) -> str | None:
        """The word after ``prefix`` on the last line of the log that starts with it; None without one."""
        try:
            with self.log_path.open("rb") as f:
                f.seek(max(0, f.seek(0, os.SEEK_END) - PROGRESS_TAIL_BYTES))
                tail = f.read().decode(errors="replace")
        except OSError:
            return None
        for line in reversed(tail.splitlines()):
            if line.startswith(prefix) and len(line.split()) > 1:
                return line.split()[1]
        return None

    @property
    def progress(self) -> tuple[float, float] | None:
        """The last ``progress <done>/<total>`` line of the log as (done, total); None before the first."""
        word = self._last_word(PROGRESS)
        if word is not None:
            with contextlib.suppress(ValueError):
                done, total = word.split("/")
                return float(done), float(total)
        return None

    @property
    def in_time(self) -> float | None:
        """The real-time drive's last in-time fraction of one second (its ``in_time`` line); None before one."""
        word = self._last_word(IN_TIME_LINE)
        if word is not None:
            with contextlib.suppress(ValueError):
                return float(word)
        return None

    @property
    def pid(self) -> int:
        """The process id."""
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit code, None while running."""
        return self.proc.returncode

    def poll(self) -> int | None:
        """Exit code, or None while running."""
        return self.proc.poll()

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` if the process still runs."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the exit (``subprocess.TimeoutExpired`` after ``timeout`` s), then for its last output."""
        code = self.proc.wait(timeout=timeout)
        self.finish()
        return code

    def stop(self, timeout: float = 30.0, send: bool = True) -> int:
        """SIGINT (if ``send``), wait; SIGKILL after ``timeout`` s (:data:`KILLED_AFTER_TIMEOUT`); the exit code."""
        if send:
            self.send_signal(signal.SIGINT)
        try:
            return self.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return KILLED_AFTER_TIMEOUT

    def kill(self) -> None:
        """SIGKILL and wait (fault injection, or the last resort)."""
        self.send_signal(signal.SIGKILL)
        self.wait(timeout=5.0)

    def finish(self) -> None:
        """With ``echo``: wait (5 s at most) until the output reader has copied everything into the log."""
        if self._reader is not None:
            self._reader.join(timeout=5.0)

    @property
    def stdout(self) -> str:
        """Everything in the log of stdout so far (with stderr when merged)."""
        if self.proc.poll() is not None:
            self.finish()
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    @property
    def stderr(self) -> str:
        """Everything written to stderr so far (the whole log when merged)."""
        if self.err_path is None:
            return self.stdout
        return self.err_path.read_text(encoding="utf-8", errors="replace")

    def tail(self, n: int = 20) -> str:
        """Last ``n`` lines of the output, without progress and timing-report lines."""
        try:
            lines = (self.stdout if self.err_path is None else self.stdout + self.stderr).splitlines()
        except OSError:
            return ""
        lines = [ln for ln in lines if not ln.startswith((PROGRESS, IN_TIME_LINE, TIMING_JSON))]
        return "\n".join(lines[-n:])

    def timing_report(self, node: str | None = None) -> dict[str, Any]:
        """The timing report node ``node`` (default: this process's first node) printed at shutdown.

        Raises:
            AssertionError: No such line in its output (with the end of both logs).
        """
        report = timing_reports_in(self.stdout).get(node or self.nodes[0])
        if report is not None:
            return report
        msg = f"{self.name}: no {TIMING_JSON.strip()} in stdout:\n{self.stdout[-2000:]}\n{self.stderr[-2000:]}"
        raise AssertionError(msg)
