"""Calibration: the puppet posed at rest by hand, its present ticks become the config's zero offsets."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from kinrig.servo import models as m
from kinrig.servo.config import PuppetConfig, load_puppet_config, write_zero_offsets
from kinrig.servo.reader import PuppetReader


def prompt_rest_pose() -> None:
    input("Torque is off. Pose the puppet in the character's rest pose, then press Enter: ")


def calibrate(
    config_path: str | Path,
    port: str | None = None,
    *,
    confirm: Callable[[], None] = prompt_rest_pose,
) -> tuple[dict[int, int], PuppetConfig]:
    """Torque off, wait for ``confirm()``, read every servo's present tick and write them back as
    ``zero_offset`` (atomically, comments kept). Returns (id → offset, the updated config)."""
    path = Path(config_path)
    config = load_puppet_config(path)
    reader = PuppetReader(config, port)
    try:
        reader.connect()  # checks ids and models, torque off
        confirm()
        offsets = reader.driver.sync_read_all(m.PRESENT_POSITION)
    finally:
        reader.shutdown()
    return offsets, write_zero_offsets(path, offsets)
