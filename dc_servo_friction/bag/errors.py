"""The one error type of bag I/O, and the one-line text of an OS error (no rclpy)."""

from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written or read; the message is one line and names the path."""


def os_text(exc: BaseException) -> str:
    """One-line text of an OS (or storage) error: its reason and, if known, the file."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f" ({exc.filename})" if exc.filename else "")
    return str(exc) or type(exc).__name__
