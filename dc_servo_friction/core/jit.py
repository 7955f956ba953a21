"""Compilation of the kernels with numba, for the offline engine only.

:func:`compile_kernel_loop` registers every recorded kernel (:mod:`dc_servo_friction.core.kernel`)
with ``numba.extending.register_jitable``, so compiled code calling a kernel compiles it, while
Python callers keep calling the plain function. The loop itself is compiled with ``cache=True``: the
machine code is stored next to the sources and loaded by later processes. numba stamps a cache only
with the source file of the compiled function itself, so a change to a kernel in another module
would load stale code; a locator here stamps the cache with the hash of every kernel module.
numba is imported only when the engine asks for the compiled loop: the ROS nodes never import it.
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from dc_servo_friction.core.kernel import kernels


def available() -> bool:
    """Return True if numba can be imported (the compiled engine is available)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


@cache
def _sources_stamp(paths: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()


@cache
def _install_locator() -> None:
    from numba.core import caching

    class KernelSourcesStamp:
        """Stamp a cache with every kernel module and take only this package's functions."""

        _py_file: str

        def get_source_stamp(self) -> str:
            modules = {inspect.getfile(fn) for fn in kernels()} | {self._py_file}
            return _sources_stamp(tuple(sorted(modules)))

        @classmethod
        def from_function(cls, py_func: Callable[..., Any], py_file: str) -> Any:
            if not py_func.__module__.startswith("dc_servo_friction."):
                return None
            return super().from_function(py_func, py_file)  # type: ignore[misc]

    # NUMBA_CACHE_DIR first (as numba does), else next to the sources; numba's own locators after these.
    class UserDirLocator(KernelSourcesStamp, caching.UserProvidedCacheLocator):
        pass

    class InTreeLocator(KernelSourcesStamp, caching.InTreeCacheLocator):
        pass

    caching.CacheImpl._locator_classes[:0] = [UserDirLocator, InTreeLocator]


@cache
def _register_kernels() -> None:
    from numba.extending import register_jitable

    for fn in kernels():
        register_jitable(fn)


def compile_kernel_loop(fn: Callable[..., Any]) -> Any:
    """Return the numba dispatcher of ``fn`` (nopython, cached on disk), kernels registered.

    Compilation itself happens on the first call with a given signature (or a cache load).
    """
    from numba import njit

    _register_kernels()
    _install_locator()
    return njit(cache=True, nogil=True)(fn)


def cache_stats(dispatcher: Any) -> tuple[int, int]:
    """Return (cache hits, cache misses) of a dispatcher from :func:`compile_kernel_loop`."""
    stats = dispatcher.stats
    return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())
