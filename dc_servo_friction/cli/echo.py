"""`dc-servo echo TOPIC`: print the messages of one live topic as `ros2 topic echo` does.

Each message is printed as YAML (fields in declaration order, arrays as block lists) followed by
``---``; ``--field effort`` (or a dotted path such as ``header.stamp``) prints one field only. The
message type comes from the graph (the topic must have a publisher; ``--timeout`` bounds the wait)
unless ``--type`` names it. The subscription is reliable if every publisher is, else best effort.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from dc_servo_friction.cli.common import CliError
from dc_servo_friction.cli.ros_session import ros_session
from dc_servo_friction.contract import UnknownMessageTypeError, message_class


def to_plain(value: Any) -> Any:
    """A rosidl message (or field value) as plain Python data in field order."""
    fields = getattr(value, "get_fields_and_field_types", None)
    if fields is not None:
        return {name: to_plain(getattr(value, name)) for name in fields()}
    if isinstance(value, (bytes, bytearray)):
        return list(value) if len(value) != 1 else value[0]
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    try:
        return [to_plain(v) for v in value]
    except TypeError:
        return str(value)


def pick(plain: Any, path: str) -> Any:
    """The value at a dotted field path of :func:`to_plain` output (CliError if absent)."""
    out = plain
    for part in path.split("."):
        if not isinstance(out, dict) or part not in out:
            have = ", ".join(out) if isinstance(out, dict) else type(out).__name__
            msg = f"--field {path!r}: no field {part!r} (fields: {have})"
            raise CliError(msg)
        out = out[part]
    return out


def format_message(msg: Any, field: str | None = None) -> str:
    """YAML text of one message (or one field), ending with the ``---`` separator line."""
    import yaml

    data = to_plain(msg)
    if field:
        data = pick(data, field)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True, width=1_000_000)
    if text.endswith("...\n"):  # a scalar: PyYAML adds a document end marker
        text = text[: -len("...\n")]
    return text + "---"


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo echo`."""
    parser.add_argument("topic", metavar="TOPIC", help="topic name, e.g. drive/state or /drive/state")
    parser.add_argument("--once", action="store_true", help="print the first message and exit")
    parser.add_argument("--field", metavar="F", help="print one field only, e.g. effort or header.stamp")
    parser.add_argument("--type", metavar="TYPE", help="message type pkg/msg/Name (default: from the graph)")
    parser.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="wait for a publisher this long (default 10 s)"
    )


def run(args: argparse.Namespace) -> int:
    """Echo the topic until SIGINT/SIGTERM (or one message with --once); exit 2 if it never appears."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    topic = "/" + args.topic.strip("/")
    try:
        with ros_session("dc_servo_echo") as ros:
            node, executor, stop = ros.node, ros.executor, ros.stop
            msgtype = args.type
            deadline = time.monotonic() + args.timeout
            infos: list[Any] = []
            while not stop:
                infos = node.get_publishers_info_by_topic(topic)
                if infos and (msgtype or infos[0].topic_type):
                    msgtype = msgtype or infos[0].topic_type
                    break
                if time.monotonic() > deadline:
                    raise CliError(f"{topic}: no publisher within {args.timeout:g} s (is the system running?)")
                executor.spin_once(timeout_sec=0.05)
            if stop:
                return 0
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=100,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.VOLATILE,
            )
            count = [0]

            def on_message(msg: Any) -> None:
                if stop or (args.once and count[0]):
                    return
                print(format_message(msg, args.field), flush=True)
                count[0] += 1
                if args.once:
                    stop.append(0)

            try:
                cls = message_class(msgtype)
            except UnknownMessageTypeError as exc:
                raise CliError(str(exc)) from None
            node.create_subscription(cls, topic, on_message, qos)
            while not stop:
                executor.spin_once(timeout_sec=0.05)
    except BrokenPipeError:  # `dc-servo echo ... | head`
        sys.stderr.close()
    return 0
