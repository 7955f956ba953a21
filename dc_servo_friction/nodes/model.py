"""The `model` node (placeholder until the ROS nodes issue lands)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction model`."""
    print("model: not implemented yet", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
