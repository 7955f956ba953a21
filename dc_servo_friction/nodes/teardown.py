"""A bounded teardown: once a node's work is flushed, the process exits with its own code, stuck or not.

Why: Fast DDS 2.14 can livelock while a participant is destroyed as peers' departures arrive
(:mod:`dc_servo_friction.shutdown` has the details). ``ros2 launch`` stops every node at once, which is
exactly when that happens. By then the node's work is done (its report is printed, the recorder's bag
is closed), so the only thing left is releasing middleware resources: normally that takes
milliseconds and cleans up the shared-memory files; when it livelocks, the process must still exit
with the node's exit code, not be cut by the stop watchdog (exit 1).

The livelocked thread spins inside C++ and may hold the GIL, so no Python thread or signal handler
can end the process. :func:`exit_after` therefore arms a POSIX timer whose expiry runs libc's
``_exit(code)`` directly in a thread of its own (``SIGEV_THREAD``): no Python code is involved.
"""

from __future__ import annotations

import ctypes
import sys

#: ``SIGEV_THREAD`` (``<signal.h>``): call a function in a new thread on expiry.
_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


class _Sigval(ctypes.Union):
    _fields_ = (("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p))


class _Sigevent(ctypes.Structure):
    # glibc's struct sigevent: sigval, signo, notify, then a 48-byte union whose SIGEV_THREAD member is
    # (function, attributes).
    _fields_ = (
        ("sigev_value", _Sigval),
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_pad", ctypes.c_byte * 32),
    )


class _Timespec(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))


class _Itimerspec(ctypes.Structure):
    _fields_ = (("it_interval", _Timespec), ("it_value", _Timespec))


def exit_after(timeout_s: float, code: int) -> bool:
    """End the process with ``_exit(code)`` in ``timeout_s`` [s] unless it has ended by then.

    Standard output and error are flushed first (``_exit`` flushes nothing). Returns False where the
    timer cannot be armed (not Linux/glibc); the caller's other safeguards (the stop watchdog) then apply.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        exit_fn = ctypes.cast(libc._exit, ctypes.c_void_p).value
    except (OSError, AttributeError):  # pragma: no cover - no libc symbols
        return False
    event = _Sigevent()
    event.sigev_notify = _SIGEV_THREAD
    event.sigev_value.sival_int = int(code) & 0xFF
    event.sigev_notify_function = exit_fn
    timer = ctypes.c_void_p()
    if libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return False
    sec = int(timeout_s)
    spec = _Itimerspec()
    spec.it_value = _Timespec(sec, max(1, int((timeout_s - sec) * 1e9)))
    return bool(libc.timer_settime(timer, 0, ctypes.byref(spec), None) == 0)
