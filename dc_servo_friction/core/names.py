"""The one list of every named choice: nodes, compensation modes, references, schedules, timing modes, storages.

The schema (:mod:`dc_servo_friction.core.schema`) takes its ``choices`` from here, and so do the core, the
nodes, the CLI, the benchmarks, the tests and ``setup.py``. Add a name here and nowhere else.

This module imports nothing: ``setup.py`` runs it as a file (``runpy.run_path``) to name the executables,
before the package's dependencies are installed.
"""

from __future__ import annotations

#: The node executables: ``ros2 run dc_servo_friction <name>`` starts ``dc_servo_friction.nodes.<name>:main``.
NODE_NAMES: tuple[str, ...] = ("drive", "model", "controller", "reference", "recorder")
#: The loop nodes that one process can host together (composition; the recorder keeps a process of its own).
COMPOSABLE_NODES: tuple[str, ...] = ("drive", "controller", "model", "reference")
#: The container executable: ``ros2 run dc_servo_friction servo --nodes drive,controller,...``
#: (``dc_servo_friction.nodes.servo:main``) hosts several loop nodes in one process.
CONTAINER_NAME = "servo"
#: How `dc-servo run` lays the nodes out over processes (``--layout``): the loop nodes in one, or one each.
LAYOUTS: tuple[str, ...] = ("composed", "processes")
#: The user-facing command (``dc_servo_friction.cli.main:main``).
CLI_NAME = "dc-servo"
#: Friction compensation modes (``compensation.mode``): the paper's two readings of eqs. 9-10 and baselines.
COMPENSATION_MODES: tuple[str, ...] = ("none", "inverse_model", "model_following", "integral", "lugre_feedforward")
#: Sources of u_hat_A in ``inverse_model`` (``compensation.u_hat_source``).
U_HAT_SOURCES: tuple[str, ...] = ("measured", "command")
#: Reference trajectories (``reference.name``).
REFERENCE_NAMES: tuple[str, ...] = ("paper", "sine", "trapezoid", "steps")
#: P gain sources (``control.Kp_schedule``).
KP_SCHEDULES: tuple[str, ...] = ("paper", "table", "fixed")
#: What happens to a gain beyond the margins (``control.stability_policy``).
STABILITY_POLICIES: tuple[str, ...] = ("clamp", "refuse")
#: Timing modes of the ROS nodes (``timing.mode``).
TIMING_MODES: tuple[str, ...] = ("realtime", "lockstep")
#: What the drive does while ``drive/command`` has a second source (``timing.multiple_publishers``).
MULTIPLE_PUBLISHER_POLICIES: tuple[str, ...] = ("safe_state", "first_wins")
#: Backends of the offline engine (``dc_servo_friction.core.engine.simulate``).
ENGINE_BACKENDS: tuple[str, ...] = ("compiled", "python")
#: rosbag2 storage plugins the recorder and ``simulate --out`` write.
STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: Kinds of fault the offline fault injection (``dc-servo simulate --fault KIND@T:D``) knows.
FAULT_KINDS: tuple[str, ...] = ("stall", "drop", "delay", "block")
