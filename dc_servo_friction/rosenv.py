"""Network hygiene for every ROS process we start (no rclpy import).

DDS traffic never leaves loopback: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and each run gets a
``ROS_DOMAIN_ID`` of its own unless one is already set (then it is kept).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping

#: Domain ids we choose from (Fast DDS ports stay valid up to 232; 0 is the shared default).
DOMAIN_RANGE = range(1, 101)
#: Domain ids of private systems (:func:`private_domain_id`): apart from :data:`DOMAIN_RANGE`, so a
#: private system never shares the domain a run or a test session picked with :func:`pick_domain_id`.
PRIVATE_DOMAIN_RANGE = range(101, 231)
_PRIVATE = itertools.count()
#: Set by a supervisor (`dc-servo run`) to its PID in its nodes' environment: a node whose parent
#: is that process asks the kernel for SIGTERM when the parent dies (nodes run in a process group
#: of their own there, out of reach of the terminal's Ctrl-C).
SUPERVISOR_ENV = "DC_SERVO_SUPERVISOR_PID"


def pick_domain_id(salt: int = 0) -> int:
    """Return a domain id derived from this process id (and ``salt``), in :data:`DOMAIN_RANGE`."""
    span = len(DOMAIN_RANGE)
    return DOMAIN_RANGE.start + (os.getpid() * 7 + salt) % span


def private_domain_id() -> int:
    """Return a domain id in :data:`PRIVATE_DOMAIN_RANGE`, a different one at each call of this process.

    The first is derived from the process id (other processes start elsewhere); the ids repeat
    only after every one of the range has been handed out.
    """
    span = len(PRIVATE_DOMAIN_RANGE)
    return PRIVATE_DOMAIN_RANGE.start + (os.getpid() * 13 + next(_PRIVATE)) % span


def apply_network_defaults() -> None:
    """Loopback-only discovery for this process unless the user chose a range (before ``rclpy.init``).

    The single node executables and `dc-servo play/echo/topics` call it, so they apply the default of
    the processes `dc-servo run` starts (:func:`ros_env`); the domain stays the user's (they must meet
    the run they look at).
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def ros_env(
    base: Mapping[str, str] | None = None,
    domain_id: int | None = None,
    force_localhost: bool = False,
) -> dict[str, str]:
    """Return a copy of ``base`` (default: os.environ) that keeps DDS on loopback in its own domain.

    An already set ``ROS_DOMAIN_ID`` is kept unless ``domain_id`` forces one. An already set
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is kept unless ``force_localhost`` (tests, benchmarks and
    `make demo` force it).
    """
    env = dict(os.environ if base is None else base)
    if force_localhost:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        # Nothing may point discovery elsewhere: static peers and Fast DDS profile files go too.
        for name in ("ROS_STATIC_PEERS", "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            env.pop(name, None)
    else:
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(pick_domain_id())
    return env
