"""A puppet config made from a robot model (MJCF): what ``kinrig puppet init ROBOT.xml`` writes.

Which servos: one per actuator that drives a hinge, in the file's actuator order (a hinge driven by several
actuators gets one servo), or, when no actuator drives a hinge, one per hinge in joint order. Ball and slide
joints get none. Ids are given in that order (default 1, 2, …).

Each servo mirrors its hinge by the joint's own name (``dof``; clips name a robot's DOFs the same way). Its
joint angle is θ = qpos − r, r the hinge's value at the model's rest (:func:`kinrig.core.pose.rest_qpos`: the
keyframe ``rest``, else ``qpos0``), the reference the mirror and the speed check use, so

    min_angle = deg(lo − r),  max_angle = deg(hi − r)       for a hinge whose range [lo, hi] the file limits,

each clipped to what the servo reaches from its zero offset z: deg((0 − z) · 2π / N) … deg((N − 1 − z) · 2π / N)
(N ticks a turn); a hinge without a range gets all of that, the servo's full turn. The zero offset is the
servo's middle tick N/2 and the direction +1, what an uncalibrated servo mounted at its middle at rest
means: ``kinrig puppet calibrate`` measures the offsets of the built puppet, and a servo that turns the
other way needs ``direction = -1``. ``max_speed`` is the model's no-load speed (6 · rpm °/s; a loaded joint
is slower: lower it there), ``gear_ratio`` 1.

The bus: a mirror cycle (:func:`~kinrig.servo.protocol.mirror_cycle_bytes` at the baud rate) waits besides for
each servo's Return Delay Time before its reply, d per reply (the factory value, 500 µs on the X-series):

    t_cycle = wire time + N_servos · d

When t_cycle with the factory d exceeds half the mirror's period (100 Hz), the config sets
``return_delay_us = 0`` (written to each servo at connect): 20 servos at 1 Mbaud take 4.5 ms of wire and
10 ms of delays, more than a whole period. Fewer servos, or a faster line, leave the servos' own value alone.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco

from kinrig.core.errors import InputError, KinrigError
from kinrig.core.naming import REST_KEY
from kinrig.core.pose import rest_qpos
from kinrig.io.atomic import write_text_atomic
from kinrig.io.robot import Robot, RobotJoint
from kinrig.servo import models as m
from kinrig.servo.config import BusConfig, PuppetConfig, config_text, full_turn, parse_puppet_config
from kinrig.servo.models import ServoModel, model_by_name
from kinrig.servo.protocol import mirror_cycle_bytes, wire_ms

#: The servo model ``kinrig puppet init`` assumes when none is given (OP3's).
DEFAULT_MODEL = "XM430-W350"
_DIGITS = 6  # decimals of a file range's degrees (rounded inwards: a limit never widens)


def needs_no_return_delay(ids: Sequence[int], models: Sequence[ServoModel], baudrate: int, rate_hz: float) -> bool:
    """Whether the factory Return Delay Time would take a mirror cycle past half its period (module docstring)."""
    delays_ms = sum(2 * (model.table.by_address[m.RETURN_DELAY_TIME.address].initial or 0) for model in models)
    cycle_ms = wire_ms(mirror_cycle_bytes(list(ids)), baudrate) + delays_ms / 1000.0
    return cycle_ms > 0.5 * 1000.0 / rate_hz


@dataclass(frozen=True)
class RobotServo:
    """One servo of a robot's puppet: the hinge it mirrors, why it was chosen, its limits (degrees from rest)."""

    joint: RobotJoint
    source: str  # "actuator <name>" or "hinge"
    min_angle: float
    max_angle: float
    note: str  # where the limits come from


def servo_joints(robot: Robot) -> tuple[list[tuple[RobotJoint, str]], str]:
    """((hinge, source) per servo, in id order; how they were chosen, in words): see the module docstring.

    InputError naming the file when the model has no hinge (saying what it has) or a hinge has no name.
    """
    hinges = [j for j in robot.joints if j.kind == "hinge"]
    if not hinges:
        kinds = ", ".join(f"{sum(j.kind == k for j in robot.joints)} {k}" for k in ("ball", "slide"))
        raise InputError(robot.path, f"no hinge joint to put a servo on (its movable joints: {kinds})")
    unnamed = [j for j in hinges if not mujoco.mj_id2name(robot.model, mujoco.mjtObj.mjOBJ_JOINT, j.id)]
    if unnamed:
        raise InputError(robot.path, f"hinge {unnamed[0].id} has no name (a servo names its hinge: add name=)")
    by_name = {j.name: j for j in hinges}
    chosen: list[tuple[RobotJoint, str]] = []
    for actuator, target in robot.actuators:
        if target in by_name and all(j.name != target for j, _ in chosen):
            chosen.append((by_name[target], f"actuator {actuator}"))
    if chosen:
        return chosen, "one per actuator driving a hinge"
    return [(j, "hinge") for j in hinges], "one per hinge"


def _inwards(low: float, high: float) -> tuple[float, float]:
    scale = 10.0**_DIGITS
    return math.ceil(low * scale - 1e-6) / scale, math.floor(high * scale + 1e-6) / scale


def robot_servos(robot: Robot, models: Sequence[ServoModel]) -> list[RobotServo]:
    """Each servo's hinge and limits (module docstring); ``models`` one per servo, in id order."""
    chosen, _ = servo_joints(robot)
    rest = rest_qpos(robot.model)
    servos = []
    for (joint, source), model in zip(chosen, models, strict=True):
        reach = full_turn(model, model.resolution // 2)
        r = float(rest[robot.model.jnt_qposadr[joint.id]])
        if joint.range is None:
            low, high = reach
            note = "no range in the file: the servo's full turn"
        else:
            low, high = _inwards(math.degrees(joint.range[0] - r), math.degrees(joint.range[1] - r))
            note = f"range {math.degrees(joint.range[0]):.4g}…{math.degrees(joint.range[1]):.4g}° from the file"
            if low < reach[0] or high > reach[1]:
                note += ", cut to the servo's turn"
            low, high = max(low, reach[0]), min(high, reach[1])  # the reach's ends are exact: no rounding
        if not low < high:
            message = f"hinge {joint.name}: its range lies outside what a {model.name} reaches from rest"
            raise InputError(robot.path, message)
        servos.append(RobotServo(joint, source, low, high, note))
    return servos


def _models(model: str | Mapping[int, str], ids: Sequence[int]) -> list[ServoModel]:
    """The servo model of each id: one name for all, or id → name covering every id (KinrigError otherwise)."""
    if isinstance(model, str):
        return [model_by_name(model)] * len(ids)
    missing = [i for i in ids if i not in model]
    if missing:
        raise KinrigError(f"--model: no model for id {', '.join(map(str, missing))} (give one for every id)")
    extra = sorted(set(model) - set(ids))
    if extra:
        raise KinrigError(f"--model: id {', '.join(map(str, extra))} is not one of the servos' ids")
    return [model_by_name(model[i]) for i in ids]


def robot_config_text(
    robot: Robot,
    output: str | Path,
    *,
    ids: Sequence[int] | None = None,
    model: str | Mapping[int, str] = DEFAULT_MODEL,
    baudrate: int = 1_000_000,
) -> str:
    """The puppet config of ``robot`` to be written at ``output`` (its ``character`` is the robot's file relative
    to it), validated by :func:`~kinrig.servo.config.parse_puppet_config`. ``ids``: one per servo, in order
    (default 1…N; KinrigError when the count differs); ``model``: a servo model name or id → name."""
    output = Path(output)
    chosen, how = servo_joints(robot)
    ids = list(range(1, len(chosen) + 1)) if ids is None else list(ids)
    if len(ids) != len(chosen):
        raise KinrigError(
            f"--ids gives {len(ids)} ids for the {len(chosen)} servos of {robot.path} ({how}: "
            f"{', '.join(j.name for j, _ in chosen)})"
        )
    models = _models(model, ids)
    servos = robot_servos(robot, models)
    tables: list[dict[str, Any]] = []
    notes = []
    for servo_id, servo_model, servo in zip(ids, models, servos, strict=True):
        tables.append(
            {
                "id": servo_id,
                "model": servo_model.name,
                "dof": servo.joint.name,
                "zero_offset": servo_model.resolution // 2,
                "direction": 1,
                "gear_ratio": 1.0,
                "min_angle": servo.min_angle,
                "max_angle": servo.max_angle,
                "max_speed": round(servo_model.no_load_rpm * 6.0, 3),
            }
        )
        notes.append(f"{servo.joint.name} ({servo.source}): {servo.note}")
    character = os.path.relpath(robot.path.resolve(), output.resolve().parent)
    names = sorted({s.name for s in models})
    span = f"{ids[0]}-{ids[-1]}" if ids == list(range(ids[0], ids[0] + len(ids))) else ", ".join(map(str, ids))
    has_rest = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_KEY, REST_KEY) >= 0
    comments = [
        f"Puppet config of the robot model {robot.path.name} (written by kinrig puppet init): {len(ids)} servos",
        f"({', '.join(names)}), ids {span}, {how}. Angles are degrees from the model's rest",
        f"({'its keyframe rest' if has_rest else 'qpos0'}); dof is the hinge's name.",
        "zero_offset (the servo's middle) and direction (1) are what an uncalibrated puppet has: once it is built,",
        f"run `kinrig puppet calibrate {output.name} --port PORT`, and set direction = -1 where a servo turns the",
        "other way. max_speed is the servo's no-load speed: lower it for loaded joints. Schema: kinrig's",
        f"hardware/README.md. Without hardware: kinrig servo-sim --config {output.name}",
    ]
    bus: dict[str, Any] = {"baudrate": baudrate}
    if needs_no_return_delay(ids, models, baudrate, BusConfig.rate_hz):
        bus["return_delay_us"] = 0
        comments += [
            f"return_delay_us = 0 (written to the servos at connect): {len(ids)} replies, each after the factory",
            f"Return Delay Time of 500 µs, would not fit a {BusConfig.rate_hz:g} Hz cycle at {baudrate} baud.",
        ]
    text = config_text(
        tables,
        bus,
        name=robot.path.stem,
        character=character,
        comments=comments,
        servo_comments=notes,
    )
    parse_puppet_config(text, output)  # the schema's own checks: what is written loads back
    return text


def write_robot_config(robot: Robot, output: str | Path, **options: Any) -> PuppetConfig:
    """Write :func:`robot_config_text` to ``output`` atomically (nothing is written on an error); the config."""
    text = robot_config_text(robot, output, **options)
    write_text_atomic(output, text)
    return parse_puppet_config(text, Path(output))
