"""One system per ROS domain on this machine: an exclusive lock per ``ROS_DOMAIN_ID``, held for a run.

With loopback-only discovery (the default of every process we start, see :mod:`.rosenv`) two
systems can only meet on one machine, so a machine-wide lock per domain id keeps them apart:
`dc-servo run` takes the lock of the domain it runs on for the whole run (``flock``: the kernel
drops it when the process ends, however it ends). Where the user chose the domain (``--domain-id``
or ``ROS_DOMAIN_ID``) and another run holds it, the run is refused at once with a line that names
the domain, the namespace and the other run's nodes; where the user did not, the run takes the
first free domain from :data:`~dc_servo_friction.rosenv.DOMAIN_RANGE`, so two runs (or two
``make demo``) never meet.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from dc_servo_friction.rosenv import DOMAIN_RANGE, pick_domain_id


class DomainInUseError(RuntimeError):
    """Another system of ours runs on the requested domain."""


def lock_dir() -> Path:
    """The machine-wide directory of the domain locks (in the temporary directory, one file per domain)."""
    return Path(tempfile.gettempdir()) / "dc_servo_friction-domains"


@dataclass
class DomainLock:
    """The lock of one domain, held until :meth:`release` or the end of the process."""

    domain: int
    file: IO[str]

    def release(self) -> None:
        """Drop the lock."""
        with contextlib.suppress(OSError):
            fcntl.flock(self.file, fcntl.LOCK_UN)
        self.file.close()


def _try_lock(domain: int, owner: Mapping[str, object]) -> DomainLock | None:
    directory = lock_dir()
    directory.mkdir(parents=True, exist_ok=True)
    f = (directory / f"{domain}.lock").open("a+", encoding="utf-8")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    f.seek(0)
    f.truncate()
    f.write(json.dumps(dict(owner)) + "\n")
    f.flush()
    return DomainLock(domain, f)


def holder(domain: int) -> dict[str, object]:
    """What the run holding ``domain`` wrote into its lock (pid, namespace, nodes, out); {} if unknown."""
    try:
        text = (lock_dir() / f"{domain}.lock").read_text(encoding="utf-8")
        return dict(json.loads(text.splitlines()[0]))
    except (OSError, ValueError, IndexError):
        return {}


def claim(domain: int | None, nodes: Sequence[str], namespace: str = "/", out: str = "") -> DomainLock:
    """Lock ``domain`` (the user's choice), or the first free domain of DOMAIN_RANGE if None.

    Raises:
        DomainInUseError: ``domain`` is held by another run (the message names domain, namespace and its
            nodes), or every domain of the range is.
    """
    owner = {"pid": os.getpid(), "namespace": namespace, "nodes": list(nodes), "out": out}
    if domain is not None:
        lock = _try_lock(domain, owner)
        if lock is None:
            other = holder(domain)
            listed = other.get("nodes")
            names = ", ".join(str(n) for n in listed) if isinstance(listed, list) and listed else "unknown"
            msg = (
                f"ROS_DOMAIN_ID={domain}, namespace {other.get('namespace', namespace)}: another system runs there "
                f"(dc-servo run, pid {other.get('pid', '?')}, nodes {names}): choose another domain or unset it"
            )
            raise DomainInUseError(msg)
        return lock
    start = pick_domain_id() - DOMAIN_RANGE.start
    for i in range(len(DOMAIN_RANGE)):
        candidate = DOMAIN_RANGE.start + (start + i) % len(DOMAIN_RANGE)
        lock = _try_lock(candidate, owner)
        if lock is not None:
            return lock
    msg = f"every ROS domain {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1} has a run of ours on this machine"
    raise DomainInUseError(msg)
