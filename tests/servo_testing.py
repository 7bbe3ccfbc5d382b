"""Puppet configs for the emulator (a test helper; tools/bench/servo.py uses it too)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kinrig.servo import config as servo_config
from kinrig.servo.config import PuppetConfig, load_puppet_config


def config_text(
    servos: Sequence[dict[str, Any]],
    bus: dict[str, Any] | None = None,
    *,
    name: str = "emulated puppet",
    character: str | None = None,
    safety: dict[str, Any] | None = None,
) -> str:
    """A puppet config: ``servos`` are [[servo]] tables (id, dof, … ; model defaults to XL430-W250 and
    zero_offset to 2048), ``bus`` the [bus] table (latency_ms defaults to 1: the emulator adds no USB delay),
    ``safety`` the [safety] table (if any)."""
    return servo_config.config_text(
        [{"model": "XL430-W250", "zero_offset": 2048, **servo} for servo in servos],
        {"latency_ms": 1.0, **(bus or {})},
        name=name,
        character=character,
        safety=safety or None,
    )


def write_config(path: str | Path, servos: Sequence[dict[str, Any]], **kwargs: Any) -> PuppetConfig:
    """Write :func:`config_text` to ``path`` and load it."""
    Path(path).write_text(config_text(servos, **kwargs))
    return load_puppet_config(path)
