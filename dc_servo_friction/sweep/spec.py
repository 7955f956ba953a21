"""What a sweep runs: grids and random samples over configuration keys, expanded into points.

``--grid KEY=START:STOP:COUNT`` (evenly spaced, both ends included) or ``--grid KEY=V1,V2,...`` (a
list) give the axes of a full grid; ``--sample KEY=uniform:LOW:HIGH`` or ``KEY=normal:MEAN:STD``
give ``n`` random draws from one seeded generator, drawn here, before any run is sent anywhere, so a
seed gives the same points on every backend. With both, every grid point runs every sample. Every
point is validated as a whole configuration before the sweep starts (:func:`expand`). Besides the
configuration keys, ``plant.friction.NAME`` sweeps the real drive's friction alone
(:mod:`~dc_servo_friction.sweep.plant`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from dc_servo_friction.core.schema import ConfigError, Value, spec_for, validate_value
from dc_servo_friction.sweep import plant

#: Distributions of ``--sample``.
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "normal")


class SweepError(ValueError):
    """A bad grid, sample or sweep option: its message is one line naming the option and the value."""


@dataclass(frozen=True)
class Grid:
    """One grid axis: a configuration key and its values (validated, in the parameter's type)."""

    key: str
    values: tuple[Value, ...]


@dataclass(frozen=True)
class Sample:
    """One sampled key: ``distribution`` with parameters (a, b) = (low, high) or (mean, std)."""

    key: str
    distribution: str
    a: float
    b: float


@dataclass(frozen=True)
class SweepSpec:
    """Grids, samples and the options that fix the points of a sweep."""

    grids: tuple[Grid, ...] = ()
    samples: tuple[Sample, ...] = ()
    n: int = 0
    seed: int = 0
    modes: tuple[str, ...] = ()
    base: Mapping[str, Value] = field(default_factory=dict)

    @property
    def keys(self) -> tuple[str, ...]:
        """Every swept key, grids first, in option order."""
        return tuple(g.key for g in self.grids) + tuple(s.key for s in self.samples)


def _split(option: str, text: str) -> tuple[str, str]:
    key, sep, rest = text.partition("=")
    if not sep or not key.strip() or not rest.strip():
        msg = f"{option} {text!r}: expected KEY=SPEC"
        raise SweepError(msg)
    key = key.strip()
    try:
        spec = spec_for(plant.config_key(key))
    except ConfigError as exc:
        msg = f"{option} {text!r}: {exc}"
        raise SweepError(msg) from None
    if spec.key in ("compensation.mode",):
        msg = f"{option} {text!r}: the modes are compared with --compare, not swept"
        raise SweepError(msg)
    return key, rest.strip()


def _float(option: str, text: str, part: str) -> float:
    try:
        value = float(part)
    except ValueError:
        msg = f"{option} {text!r}: {part!r} is not a number"
        raise SweepError(msg) from None
    if not np.isfinite(value):
        msg = f"{option} {text!r}: {part!r} is not a finite number"
        raise SweepError(msg)
    return value


def _validated(option: str, text: str, key: str, value: object) -> Value:
    try:
        return validate_value(plant.config_key(key), value)
    except ConfigError as exc:
        msg = f"{option} {text!r}: {exc}"
        raise SweepError(msg) from None


def parse_grid(text: str) -> Grid:
    """Parse ``KEY=START:STOP:COUNT`` or ``KEY=V1,V2,...``; raise :class:`SweepError` if bad."""
    option = "--grid"
    key, rest = _split(option, text)
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) != 3:
            msg = f"{option} {text!r}: expected START:STOP:COUNT"
            raise SweepError(msg)
        start, stop = _float(option, text, parts[0]), _float(option, text, parts[1])
        try:
            count = int(parts[2])
        except ValueError:
            count = 0
        if count < 2 or str(count) != parts[2].strip():
            msg = f"{option} {text!r}: COUNT = {parts[2]!r} must be an integer >= 2"
            raise SweepError(msg)
        if start == stop:
            msg = f"{option} {text!r}: START and STOP are equal"
            raise SweepError(msg)
        raw: Sequence[object] = [float(v) for v in np.linspace(start, stop, count)]
    else:
        raw = [part.strip() for part in rest.split(",")]
        if any(not part for part in raw):
            msg = f"{option} {text!r}: empty list item"
            raise SweepError(msg)
    values = tuple(_validated(option, text, key, v) for v in raw)
    if len(set(map(repr, values))) != len(values):
        msg = f"{option} {text!r}: repeated value"
        raise SweepError(msg)
    return Grid(key, values)


def parse_sample(text: str) -> Sample:
    """Parse ``KEY=uniform:LOW:HIGH`` or ``KEY=normal:MEAN:STD``; raise :class:`SweepError` if bad."""
    option = "--sample"
    key, rest = _split(option, text)
    kind = spec_for(plant.config_key(key)).kind
    if kind is not float:
        msg = f"{option} {text!r}: {key} is not a real-valued parameter"
        raise SweepError(msg)
    parts = rest.split(":")
    if len(parts) != 3 or parts[0] not in DISTRIBUTIONS:
        msg = f"{option} {text!r}: expected {' or '.join(d + ':A:B' for d in DISTRIBUTIONS)}"
        raise SweepError(msg)
    a, b = _float(option, text, parts[1]), _float(option, text, parts[2])
    if parts[0] == "uniform" and not a < b:
        msg = f"{option} {text!r}: expected LOW < HIGH"
        raise SweepError(msg)
    if parts[0] == "normal" and not b > 0.0:
        msg = f"{option} {text!r}: expected STD > 0"
        raise SweepError(msg)
    return Sample(key, parts[0], a, b)


def build(
    grids: Sequence[str],
    samples: Sequence[str],
    *,
    n: int | None,
    seed: int,
    modes: Sequence[str],
    base: Mapping[str, Value],
) -> SweepSpec:
    """Parse the options into a :class:`SweepSpec`; raise :class:`SweepError` if they do not make a sweep."""
    gs = tuple(parse_grid(g) for g in grids)
    ss = tuple(parse_sample(s) for s in samples)
    keys = [g.key for g in gs] + [s.key for s in ss]
    for key in keys:
        if keys.count(key) > 1:
            msg = f"{key} is swept twice"
            raise SweepError(msg)
    if not keys:
        msg = "nothing to sweep: give --grid KEY=... or --sample KEY=..."
        raise SweepError(msg)
    if ss and (n is None or n < 1):
        msg = f"--n = {n!r}: --sample needs --n >= 1 draws"
        raise SweepError(msg)
    if not ss and n is not None:
        msg = "--n without --sample"
        raise SweepError(msg)
    return SweepSpec(gs, ss, n or 0, seed, tuple(modes), dict(base))


def draws(spec: SweepSpec) -> list[dict[str, Value]]:
    """The ``n`` random draws of the sampled keys (one generator, seeded; key order as given)."""
    if not spec.samples:
        return [{}]
    rng = np.random.default_rng(spec.seed)
    columns = []
    for s in spec.samples:
        if s.distribution == "uniform":
            columns.append(rng.uniform(s.a, s.b, spec.n))
        else:
            columns.append(rng.normal(s.a, s.b, spec.n))
    return [{s.key: float(col[j]) for s, col in zip(spec.samples, columns, strict=True)} for j in range(spec.n)]


@dataclass(frozen=True)
class Point:
    """One configuration of a sweep: its index, the swept values and the full validated values."""

    index: int
    swept: dict[str, Value]
    values: dict[str, Value]


def expand(spec: SweepSpec) -> list[Point]:
    """Every point of the sweep, validated as a whole configuration; raise :class:`SweepError` on the first bad one."""
    axes = [[(g.key, v) for v in g.values] for g in spec.grids]
    points: list[Point] = []
    for combo in itertools.product(*axes):
        for draw in draws(spec):
            swept: dict[str, Value] = dict(combo)
            for key, value in draw.items():
                swept[key] = _validated("--sample", f"{key}={value!r}", key, value)
            values = {**spec.base, **swept}
            try:
                plant.build(values)
            except ConfigError as exc:
                shown = ", ".join(f"{k}={v!r}" for k, v in swept.items())
                msg = f"point {len(points)} ({shown}): {exc}"
                raise SweepError(msg) from None
            points.append(Point(len(points), swept, values))
    return points


def run_id(point: Point, mode: str) -> str:
    """A stable id of one run: the full values and the mode (the same run gets the same id on every rerun)."""
    text = json.dumps({"values": point.values, "mode": mode}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]
