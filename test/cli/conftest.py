"""Shared settings of the CLI tests (same reason as test/core/conftest.py).

OpenBLAS threads: the core calls LAPACK on tiny matrices (np.roots in the margin search, expm,
cont2discrete). On this 2-core machine under load, OpenBLAS's thread pool makes each call ~15x slower
(max_gain 2.1 s instead of 0.13 s), so the tests pin it to one thread. This must run before numpy is
imported; pytest imports conftest files before the test modules.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
