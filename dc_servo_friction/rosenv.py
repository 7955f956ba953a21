"""Network hygiene for every ROS process we start (no rclpy import).

DDS traffic never leaves loopback: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and each run gets a
``ROS_DOMAIN_ID`` of its own unless one is already set (then it is kept).

With loopback discovery no socket is bound beyond loopback either. rmw_fastrtps's own LOCALHOST
participant binds its UDP sockets on 0.0.0.0 and one on every interface, and a Fast DDS profile
cannot change that (the rmw adds its own transport). So where the loopback range is the only wish
(no static peers, no profile file of the user's, Fast DDS), a process of ours asks the rmw for the
system default and loads :data:`LOOPBACK_PROFILE`: the same participant, whitelisted to 127.0.0.1
(:func:`apply_network_defaults`, in processes that :func:`claim_process`). :func:`user_env` gives
the environment back as the user set it, for the processes it starts.

The profile also sets the endpoints' QoS that rmw_fastrtps would otherwise force
(:data:`QOS_FROM_XML_ENV`): the same, except that readers allocate each sample's memory while they
hold it and free it after (Fast DDS's DYNAMIC history memory), instead of keeping every history
slot at the size of the largest sample it ever held. So a flood of oversized messages leaves no
lasting memory behind (docs/faults.md).
"""

from __future__ import annotations

import fcntl
import ipaddress
import itertools
import os
import socket
import struct
from collections.abc import Mapping, MutableMapping
from pathlib import Path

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

RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: The Fast DDS profile that keeps every socket on 127.0.0.1 (package data).
LOOPBACK_PROFILE = Path(__file__).with_name("fastdds_loopback.xml")
#: The variable Fast DDS 2.x reads its default profile file from.
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: Set to 1, rmw_fastrtps takes the endpoints' QoS from the profile instead of forcing its own.
QOS_FROM_XML_ENV = "RMW_FASTRTPS_USE_QOS_FROM_XML"
#: Set (to the user's range) where :func:`apply_network_defaults` replaced the rmw's loopback range
#: with :data:`LOOPBACK_PROFILE`.
LOOPBACK_MARK = "DC_SERVO_LOOPBACK_PROFILE"
#: Variables that mean the user configured discovery or Fast DDS beyond the range: then the rmw's
#: own loopback participant is used as it is.
_USER_NETWORK_VARS = (
    "ROS_STATIC_PEERS",
    "ROS_LOCALHOST_ONLY",
    PROFILE_ENV,
    "FASTDDS_DEFAULT_PROFILES_FILE",
    QOS_FROM_XML_ENV,
    "RMW_FASTRTPS_PUBLICATION_MODE",  # ignored where the QoS come from the profile
)
_FASTDDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
_own_process = [False]


def claim_process() -> None:
    """Declare this process ours from its start: no ROS participant exists in it yet.

    Entry points call it (a node executable, `dc-servo` as a command). Fast DDS reads its profile
    file once per process, at the first participant; a process that already had one (a test, a
    user's script that runs our code among its own participants) would get the system default
    without the profile, i.e. multicast on every interface. So :func:`apply_network_defaults` loads the profile
    only in a claimed process.
    """
    _own_process[0] = True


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
    the run they look at). In a process of ours (:func:`claim_process`) with the loopback range it
    also keeps every socket on loopback (:func:`loopback_profile_applies`): the rmw is asked for the
    system default with :data:`LOOPBACK_PROFILE` loaded.
    """
    os.environ.setdefault(RANGE_ENV, "LOCALHOST")
    if _own_process[0] and loopback_profile_applies(os.environ):
        os.environ[LOOPBACK_MARK] = os.environ[RANGE_ENV]
        os.environ[RANGE_ENV] = "SYSTEM_DEFAULT"
        os.environ[PROFILE_ENV] = str(LOOPBACK_PROFILE)
        os.environ[QOS_FROM_XML_ENV] = "1"


def loopback_profile_applies(env: Mapping[str, str]) -> bool:
    """True if ``env`` asks for loopback discovery and nothing else of the network, on Fast DDS."""
    return (
        env.get(RANGE_ENV) == "LOCALHOST"
        and LOOPBACK_PROFILE.is_file()  # without it the system default would be multicast everywhere
        and LOOPBACK_MARK not in env
        and not any(env.get(name) for name in _USER_NETWORK_VARS)
        and env.get("RMW_IMPLEMENTATION", "") in _FASTDDS_RMWS
    )


def user_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Undo :func:`apply_network_defaults`'s profile in ``env`` (in place): the variables as the user set them."""
    asked = env.pop(LOOPBACK_MARK, None)
    if asked is not None:
        env[RANGE_ENV] = asked
        env.pop(PROFILE_ENV, None)
        env.pop(QOS_FROM_XML_ENV, None)
    return env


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
    user_env(env)  # each child applies the defaults itself
    if force_localhost:
        env[RANGE_ENV] = "LOCALHOST"
        # Nothing may point discovery elsewhere: static peers and Fast DDS profile files go too.
        for name in ("ROS_STATIC_PEERS", "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            env.pop(name, None)
    else:
        env.setdefault(RANGE_ENV, "LOCALHOST")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(pick_domain_id())
    return env


#: ioctl requests and interface flags of Linux (<linux/sockios.h>, <net/if.h>).
_SIOCGIFFLAGS, _SIOCGIFADDR = 0x8913, 0x8915
_IFF_LOOPBACK, _IFF_RUNNING = 0x8, 0x40


def running_ipv4_interfaces() -> list[str]:
    """Names of this network namespace's interfaces that Fast DDS would use now: running, not loopback, IPv4.

    Fast DDS lists the interfaces once, when a participant is created, and skips those that are not
    running (no carrier yet); it does not look again, so a participant created before the link came up
    is reachable on loopback only. Empty where the interfaces cannot be read (not Linux).
    """
    names = []
    try:
        interfaces = socket.if_nameindex()
    except OSError:
        return []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _, name in interfaces:
            request = struct.pack("16s16x", name.encode()[:15])
            try:
                (flags,) = struct.unpack_from("H", fcntl.ioctl(sock.fileno(), _SIOCGIFFLAGS, request), 16)
                fcntl.ioctl(sock.fileno(), _SIOCGIFADDR, request)  # fails without an IPv4 address
            except OSError:
                continue
            if flags & _IFF_RUNNING and not flags & _IFF_LOOPBACK:
                names.append(name)
    return names


def static_peers_warning(env: Mapping[str, str]) -> str | None:
    """A warning if ``ROS_STATIC_PEERS`` names another host but no interface could reach it yet, else None."""
    peers = [p.strip() for p in env.get("ROS_STATIC_PEERS", "").split(";") if p.strip()]

    def is_loopback(peer: str) -> bool:
        try:
            return ipaddress.ip_address(peer).is_loopback
        except ValueError:
            return peer == "localhost"

    remote = [p for p in peers if not is_loopback(p)]
    if not remote or running_ipv4_interfaces():
        return None
    return (
        f"ROS_STATIC_PEERS names {', '.join(remote)}, but no network interface here is up with an IPv4 address: "
        "Fast DDS lists the interfaces once, at start, so this process will be reachable on loopback only; "
        "start it after the link is up"
    )
