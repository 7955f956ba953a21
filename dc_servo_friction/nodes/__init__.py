"""Thin rclpy adapters over the numerical core, one executable per node.

A node's matrices are tiny (a few states): BLAS threads only add hand-offs, which on a loaded
machine cost far more than the solves (a runtime parameter check, the margin search). So a node
process runs BLAS on one thread unless the user set the thread count (this runs before any node
module imports numpy).
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
