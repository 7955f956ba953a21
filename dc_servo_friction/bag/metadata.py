"""Run metadata of a bag: the ``custom_data`` map, its sidecar copy and the git revision (no rclpy).

The keys are listed in the package docstring (:mod:`dc_servo_friction.bag`).
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import subprocess
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from dc_servo_friction import __version__

if TYPE_CHECKING:
    from dc_servo_friction.core.params import Config
    from dc_servo_friction.core.schedule import GainDecision

#: Value of the ``format`` custom_data key.
FORMAT = "dc_servo_friction/1"
#: Name of the copy of custom_data written when the recording starts.
SIDECAR = "custom_data.json"


@functools.lru_cache(maxsize=1)
def git_revision() -> str:
    """Git commit of the package source (``-dirty`` if tracked files changed), or ``unknown``."""
    where = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    rev = head.stdout.strip()
    return rev + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def utc_now_iso() -> str:
    """Current wall-clock time, ISO 8601 UTC with microseconds."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")


def gain_json(gain: GainDecision) -> str:
    """JSON of a Kp decision: kp, requested, limit [V/rad], clamped and the margins."""
    return json.dumps(
        {
            "kp": gain.kp,
            "requested": gain.requested,
            "limit": gain.limit,
            "clamped": gain.clamped,
            "margins": asdict(gain.margins),
            "tau_q": gain.tau_q,
            "comp_gain": gain.comp_gain,
            "guard_note": gain.guard_note,
            "loop": gain.loop.as_dict() if gain.loop is not None else None,
        }
    )


def custom_data_for(
    config: Config,
    *,
    writer: str,
    timing_mode: str,
    gain: GainDecision | None = None,
    start_time: str | None = None,
    stamp_origin_ns: int = 0,
    node_parameters: Mapping[str, Mapping[str, object]] | None = None,
) -> dict[str, str]:
    """Build the ``custom_data`` of a bag (see the package docstring for the keys).

    Args:
        config: The run's configuration.
        writer: ``simulate`` or ``recorder``.
        timing_mode: ``offline``, ``lockstep`` or ``realtime``.
        gain: Kp decision (default: scheduled from ``config`` by the engine's rule).
        start_time: Wall-clock start, ISO 8601 (default: now).
        stamp_origin_ns: Stamp of sample 0 [ns].
        node_parameters: Parameters of every node, when known.
    """
    if gain is None:
        from dc_servo_friction.core.engine import gain_for

        gain = gain_for(config)
    values = config.to_values()
    data = {
        "format": FORMAT,
        "writer": writer,
        "config": json.dumps(values, sort_keys=True),
        "package_version": __version__,
        "git_revision": git_revision(),
        "timing_mode": timing_mode,
        "compensation_mode": config.compensation.mode,
        "reference": json.dumps({k.partition(".")[2]: v for k, v in values.items() if k.startswith("reference.")}),
        "gain": gain_json(gain),
        "start_time": start_time or utc_now_iso(),
        "period_ns": repr(config.control.dt_s * 1.0e9),
        "stamp_origin_ns": str(int(stamp_origin_ns)),
    }
    if node_parameters is not None:
        data["node_parameters"] = json.dumps(node_parameters, sort_keys=True, default=str)
    return data


def write_sidecar(path: Path, custom_data: Mapping[str, str]) -> None:
    """Write ``custom_data.json`` into the bag directory (for recordings that never close)."""
    (path / SIDECAR).write_text(json.dumps(dict(custom_data), indent=1, sort_keys=True) + "\n", encoding="utf-8")


def load_sidecar(directory: Path) -> dict[str, str]:
    """The ``custom_data.json`` of a bag directory (empty if absent or unreadable)."""
    file = directory / SIDECAR
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def metadata_custom_data(bag: Path) -> dict[str, str]:
    """The ``custom_data`` map of a bag directory's ``metadata.yaml`` (empty if absent)."""
    import yaml

    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
