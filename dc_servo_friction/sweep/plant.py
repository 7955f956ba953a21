"""Swept keys of the real drive's friction apart from what the controller believes: ``plant.friction.*``.

``friction.*`` is the friction of the real drive and also what the model-based baseline
(``lugre_feedforward``) and the paper reference's frequency (from ``friction.vs``) take as known. A
key ``plant.friction.NAME`` changes only the real drive's ``NAME`` (the engine's ``plant_friction``),
so a sweep can show what a wrong friction model costs. It takes the values and the checks of
``friction.NAME``; it is a sweep key (``--grid`` / ``--sample``), not a configuration key.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from dc_servo_friction.core.params import Config, FrictionParams
from dc_servo_friction.core.schema import Value

#: Prefix of the keys that change only the real drive's friction.
PLANT_FRICTION = "plant.friction."


def config_key(key: str) -> str:
    """The configuration key whose values and checks ``key`` takes (``friction.NAME`` for a plant key)."""
    return "friction." + key.removeprefix(PLANT_FRICTION) if key.startswith(PLANT_FRICTION) else key


def split(values: Mapping[str, Value]) -> tuple[dict[str, Value], dict[str, Value]]:
    """(configuration values, plant friction overrides by field name) of a point's values."""
    config = {k: v for k, v in values.items() if not k.startswith(PLANT_FRICTION)}
    plant = {k.removeprefix(PLANT_FRICTION): v for k, v in values.items() if k.startswith(PLANT_FRICTION)}
    return config, plant


def plant_friction(config: Config, overrides: Mapping[str, Value]) -> FrictionParams | None:
    """The real drive's friction: ``config.friction`` with ``overrides`` (validated), or None without any."""
    changes: dict[str, Any] = dict(overrides)
    return replace(config.friction, **changes) if changes else None


def build(values: Mapping[str, Value]) -> tuple[Config, FrictionParams | None]:
    """The configuration and the real drive's friction (None: ``config.friction``) of a point's values."""
    config_values, overrides = split(values)
    config = Config.from_values(config_values)
    return config, plant_friction(config, overrides)
