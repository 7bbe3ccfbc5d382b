"""Puppet configs: which servo mirrors which skeleton DOF, and how (TOML; schema in hardware/README.md).

A servo's joint angle θ is the DOF's qpos minus its rest-pose value (radians). Its goal tick is

    tick(θ) = zero_offset + direction · gear_ratio · θ · resolution / 2π,

so ``zero_offset`` is the tick at the rest pose, ``direction`` (±1) flips the sense of rotation and
``gear_ratio`` is servo turns per joint turn. ``min_angle``/``max_angle`` (degrees of θ) bound every
command; ``max_speed`` (degrees of θ per second) bounds every step: |Δtick| ≤ max_speed · dt · |dtick/dθ|.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kinrig.core.errors import InputError, KinrigError
from kinrig.io.atomic import write_text_atomic
from kinrig.io.textfile import read_text
from kinrig.servo.models import ServoModel, model_by_name

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: A DOF name: a hinge's own name in the model (a robot's joint name, a named rig joint's ``<name>_<axis>``) or
#: ``joint_<i>_<axis>`` (rig joint i; :func:`kinrig.core.naming.dof_hinge` resolves both when the model is bound).
HINGE_PATTERN = re.compile(r"\S+")
BAUD_RATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)  # X-series rates the SDK accepts
COURSE_PREFIX = "course:"


@dataclass(frozen=True)
class ServoConfig:
    id: int
    model: ServoModel
    dof: str
    zero_offset: int
    direction: int = 1
    gear_ratio: float = 1.0
    min_angle: float = -90.0  # degrees of joint angle from rest
    max_angle: float = 90.0
    max_speed: float = 180.0  # degrees of joint angle per second

    @property
    def ticks_per_rad(self) -> float:
        """d tick / d θ (signed by ``direction``)."""
        return self.direction * self.gear_ratio * self.model.resolution / (2.0 * math.pi)

    def tick(self, angle: float) -> float:
        """Goal tick (unrounded) for joint angle ``angle`` (radians from rest)."""
        return self.zero_offset + self.ticks_per_rad * angle

    def angle(self, tick: float) -> float:
        """Joint angle (radians from rest) at ``tick``."""
        return (tick - self.zero_offset) / self.ticks_per_rad

    @property
    def tick_limits(self) -> tuple[int, int]:
        """(lowest, highest) tick a command may take: the angle limits, rounded inwards."""
        a, b = self.tick(math.radians(self.min_angle)), self.tick(math.radians(self.max_angle))
        low, high = min(a, b), max(a, b)
        return math.ceil(low - 1e-9), math.floor(high + 1e-9)

    def step_ticks(self, dt: float) -> int:
        """Largest |Δtick| in one cycle of ``dt`` seconds (at least 1, so a servo can always move)."""
        return max(1, math.floor(math.radians(self.max_speed) * dt * abs(self.ticks_per_rad)))

    @property
    def profile_velocity(self) -> int:
        """Profile Velocity (units of 0.229 rpm) matching ``max_speed``: the servo's own speed cap."""
        rpm = self.max_speed * self.gear_ratio / 6.0  # deg/s of the servo shaft → rev/min
        return max(1, math.ceil(rpm / self.model.velocity_unit_rpm))

    @property
    def label(self) -> str:
        return f"servo {self.id} ({self.dof})"


@dataclass(frozen=True)
class BusConfig:
    port: str | None = None
    baudrate: int = 1_000_000
    latency_ms: float = 16.0  # USB adapter latency timer (FTDI default 16; 1 after setting it low)
    rate_hz: float = 100.0
    read_every: int = 1  # GroupSyncRead of present positions every N cycles
    error_poll_every: int = 10  # read Hardware Error Status every N cycles
    watchdog_s: float = 0.5  # hold when no new pose arrived for this long
    retries: int = 3
    reconnect_interval_s: float = 0.5
    recover_alerts: bool = True  # reboot a servo that raised a hardware alert and carry on
    return_delay_us: int | None = None  # write Return Delay Time (EEPROM) at connect if set


@dataclass(frozen=True)
class SafetyConfig:
    """The second safety layer (hardware/README.md): the servos' own Bus Watchdog, stall and heat guards."""

    bus_watchdog_ms: int = 100  # armed at connect (20 ms units, rounded up; 0 = off)
    stall_share: float = 0.8  # present current (load) above this share of the model's stall current …
    stall_s: float = 0.3  # … for this long: that servo's goal is frozen where it is
    stall_off_s: float = 1.0  # still above it this much longer: its torque goes off
    heat_margin_c: float = 10.0  # Present Temperature within this of Temperature Limit: speed derated
    heat_derate: float = 0.5  # the share of max_speed a hot servo keeps
    heat_off_margin_c: float = 3.0  # within this of the limit: torque off
    poll_every: int = 5  # read Present Current every N cycles (temperature and watchdog: every error poll)


@dataclass(frozen=True)
class PuppetConfig:
    path: Path | None
    name: str
    character: Path | None
    bus: BusConfig
    servos: list[ServoConfig] = field(default_factory=list)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    @property
    def ids(self) -> list[int]:
        return [s.id for s in self.servos]

    def servo(self, servo_id: int) -> ServoConfig:
        for s in self.servos:
            if s.id == servo_id:
                return s
        raise KeyError(servo_id)


_SERVO_KEYS = {
    "id": int,
    "model": str,
    "dof": str,
    "zero_offset": int,
    "direction": int,
    "gear_ratio": float,
    "min_angle": float,
    "max_angle": float,
    "max_speed": float,
}
_BUS_KEYS = {
    "port": str,
    "baudrate": int,
    "latency_ms": float,
    "rate_hz": float,
    "read_every": int,
    "error_poll_every": int,
    "watchdog_s": float,
    "retries": int,
    "reconnect_interval_s": float,
    "recover_alerts": bool,
    "return_delay_us": int,
}
_SAFETY_KEYS = {
    "bus_watchdog_ms": int,
    "stall_share": float,
    "stall_s": float,
    "stall_off_s": float,
    "heat_margin_c": float,
    "heat_derate": float,
    "heat_off_margin_c": float,
    "poll_every": int,
}


def _table_lines(text: str) -> tuple[dict[str, int], list[int]]:
    """1-based line of each ``[table]`` header (by name) and of each ``[[servo]]`` header."""
    tables: dict[str, int] = {}
    servos = []
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        match = re.fullmatch(r"\[\s*([A-Za-z_]+)\s*\](\s*#.*)?", stripped)
        if match:
            tables[match.group(1)] = number
        elif re.fullmatch(r"\[\[\s*servo\s*\]\](\s*#.*)?", stripped):
            servos.append(number)
    return tables, servos


def _parse_table(
    data: dict[str, Any], name: str, keys: dict[str, type], text: str, path: Path, line: int | None
) -> dict[str, Any]:
    """The typed values of table ``[name]`` (absent: none); InputError at the line of a bad key."""
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        raise InputError(path, f"{name} must be a table ([{name}])", line)
    values = {}
    for key, value in raw.items():
        where = _key_line(text, line, key)
        if key not in keys:
            raise InputError(path, f"[{name}]: unknown key {key!r} (expected {', '.join(keys)})", where)
        values[key] = _typed(path, where, f"[{name}]", key, value, keys[key])
    return values


def _key_line(text: str, start: int | None, key: str) -> int | None:
    """Line of ``key = …`` in the table whose header is on line ``start`` (the header if not found)."""
    if start is None:
        return None
    lines = text.splitlines()
    for number in range(start + 1, len(lines) + 1):
        stripped = lines[number - 1].strip()
        if stripped.startswith("["):
            break
        if re.match(rf"{re.escape(key)}\s*=", stripped):
            return number
    return start


def _typed(path: Path, line: int | None, where: str, key: str, value: Any, kind: type) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is not bool and isinstance(value, bool) or not isinstance(value, kind):
        raise InputError(path, f"{where}: {key} must be {kind.__name__}, got {value!r}", line)
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(path, f"{where}: {key} must be finite, got {value!r}", line)
    return value


def resolve_character(value: str, base: Path) -> Path:
    """``course:NAME`` → the course bundle NAME; any other string is a path relative to ``base``.

    KinrigError (one line) for ``course:NAME`` when the course's bundles are not available.
    """
    from kinrig.io.paths import course_bundle

    if value.startswith(COURSE_PREFIX):
        return course_bundle(value[len(COURSE_PREFIX) :])
    return (base / value).resolve()


def parse_puppet_config(text: str, path: Path) -> PuppetConfig:
    """Parse and validate config ``text`` (``path`` names it in errors and anchors relative paths)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        match = re.search(r"line (\d+)", str(err))
        raise InputError(path, f"not valid TOML: {err}", int(match.group(1)) if match else None) from None
    table_lines, servo_lines = _table_lines(text)
    bus_line, safety_line = table_lines.get("bus"), table_lines.get("safety")
    known_top = {"name", "character", "bus", "safety", "servo"}
    for key in data:
        if key not in known_top:
            raise InputError(path, f"unknown key {key!r} (expected one of {', '.join(sorted(known_top))})")

    bus = BusConfig(**_parse_table(data, "bus", _BUS_KEYS, text, path, bus_line))

    def bus_check(ok: bool, key: str, message: str) -> None:
        if not ok:
            raise InputError(path, f"[bus]: {key} {message}", _key_line(text, bus_line, key))

    bus_check(bus.baudrate in BAUD_RATES, "baudrate", f"must be one of {BAUD_RATES}, got {bus.baudrate}")
    bus_check(bus.latency_ms >= 0, "latency_ms", "must be ≥ 0")
    bus_check(0 < bus.rate_hz <= 2000, "rate_hz", f"must be in (0, 2000], got {bus.rate_hz}")
    bus_check(bus.read_every >= 1, "read_every", "must be ≥ 1")
    bus_check(bus.error_poll_every >= 1, "error_poll_every", "must be ≥ 1")
    bus_check(bus.watchdog_s > 0, "watchdog_s", "must be > 0")
    bus_check(bus.retries >= 0, "retries", "must be ≥ 0")
    bus_check(bus.reconnect_interval_s > 0, "reconnect_interval_s", "must be > 0")
    bus_check(bus.return_delay_us is None or 0 <= bus.return_delay_us <= 508, "return_delay_us", "must be 0…508")

    safety = SafetyConfig(**_parse_table(data, "safety", _SAFETY_KEYS, text, path, safety_line))

    def safety_check(ok: bool, key: str, message: str) -> None:
        if not ok:
            raise InputError(path, f"[safety]: {key} {message}", _key_line(text, safety_line, key))

    watchdog = safety.bus_watchdog_ms
    safety_check(0 <= watchdog <= 2540, "bus_watchdog_ms", f"must be 0 (off) … 2540, got {watchdog}")
    safety_check(0 < safety.stall_share <= 1, "stall_share", f"must be in (0, 1], got {safety.stall_share}")
    safety_check(safety.stall_s > 0, "stall_s", "must be > 0")
    safety_check(safety.stall_off_s > 0, "stall_off_s", "must be > 0")
    safety_check(0 < safety.heat_derate <= 1, "heat_derate", f"must be in (0, 1], got {safety.heat_derate}")
    safety_check(safety.heat_off_margin_c >= 0, "heat_off_margin_c", "must be ≥ 0")
    safety_check(safety.heat_margin_c > safety.heat_off_margin_c, "heat_margin_c", "must be above heat_off_margin_c")
    safety_check(safety.poll_every >= 1, "poll_every", "must be ≥ 1")

    raw_servos = data.get("servo", [])
    if not isinstance(raw_servos, list) or not raw_servos:
        raise InputError(path, "no servos: add one [[servo]] table per servo")
    servos: list[ServoConfig] = []
    for k, raw in enumerate(raw_servos):
        start = servo_lines[k] if k < len(servo_lines) else None
        where = f"servo #{k + 1}"
        for key in raw:
            if key not in _SERVO_KEYS:
                message = f"{where}: unknown key {key!r} (expected {', '.join(_SERVO_KEYS)})"
                raise InputError(path, message, _key_line(text, start, key))
        for key in ("id", "model", "dof", "zero_offset"):
            if key not in raw:
                raise InputError(path, f"{where}: missing {key}", start)
        values = {
            key: _typed(path, _key_line(text, start, key), where, key, v, _SERVO_KEYS[key]) for key, v in raw.items()
        }
        where = f"servo {values['id']} ({values['dof']})"

        def check(ok: bool, key: str, message: str, where: str = where, start: int | None = start) -> None:
            if not ok:
                raise InputError(path, f"{where}: {key} {message}", _key_line(text, start, key))

        check(0 <= values["id"] <= 252, "id", f"must be 0…252, got {values['id']}")
        check(values["id"] not in {s.id for s in servos}, "id", f"{values['id']} is used twice")
        dof_ok = HINGE_PATTERN.fullmatch(values["dof"]) is not None
        check(dof_ok, "dof", "must name a hinge: joint_<i>_<x|y|z>, or the hinge's own name (a robot's joint name)")
        try:
            values["model"] = model_by_name(values["model"])
        except KinrigError as err:
            raise InputError(path, f"{where}: {err}", _key_line(text, start, "model")) from None
        servo = ServoConfig(**values)
        top = servo.model.max_position
        check(servo.direction in (1, -1), "direction", f"must be 1 or -1, got {servo.direction}")
        check(servo.gear_ratio > 0, "gear_ratio", f"must be > 0, got {servo.gear_ratio}")
        check(servo.min_angle < servo.max_angle, "min_angle", f"({servo.min_angle}) must be below max_angle")
        check(servo.max_speed > 0, "max_speed", f"must be > 0, got {servo.max_speed}")
        check(0 <= servo.zero_offset <= top, "zero_offset", f"must be 0…{top}, got {servo.zero_offset}")
        low, high = servo.tick_limits
        check(
            low >= 0 and high <= top,
            "max_angle" if (servo.direction > 0) == (high > top) else "min_angle",
            f"puts ticks {low}…{high} outside the {servo.model.name}'s 0…{top} (zero_offset {servo.zero_offset})",
        )
        servos.append(servo)

    name = data.get("name", path.stem)
    character = data.get("character")
    if character is not None and not isinstance(character, str):
        raise InputError(path, f"character must be a string, got {character!r}")
    try:
        character_path = resolve_character(character, path.parent) if character else None
    except KinrigError as err:
        line = next((n for n, s in enumerate(text.splitlines(), 1) if re.match(r"character\s*=", s.strip())), None)
        raise InputError(path, f"character {character!r}: {err}", line) from None
    return PuppetConfig(
        path=path,
        name=str(name),
        character=character_path,
        bus=bus,
        servos=servos,
        safety=safety,
    )


def toml_value(value: Any) -> str:
    """``value`` (bool, int, float, str) as a TOML value (floats as ``repr``: they read back exactly)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def config_text(
    servos: Sequence[Mapping[str, Any]],
    bus: Mapping[str, Any] | None = None,
    *,
    name: str,
    character: str | None = None,
    safety: Mapping[str, Any] | None = None,
    comments: Sequence[str] = (),
    servo_comments: Sequence[str] | None = None,
) -> str:
    """The text of a puppet config: ``comments`` (``#`` lines first), ``name``, ``character``, the ``[bus]`` and
    ``[safety]`` tables (when given) and one ``[[servo]]`` table per entry of ``servos`` (keys in their order),
    its header followed by ``# servo_comments[k]`` when given. Not validated: :func:`parse_puppet_config` it."""
    lines = [f"# {line}".rstrip() for line in comments]
    lines.append(f"name = {toml_value(name)}")
    if character:
        lines.append(f"character = {toml_value(character)}")
    for table, values in (("bus", bus), ("safety", safety)):
        if values is not None:
            lines += ["", f"[{table}]"] + [f"{key} = {toml_value(value)}" for key, value in values.items()]
    for k, servo in enumerate(servos):
        note = servo_comments[k] if servo_comments is not None else ""
        lines += ["", "[[servo]]" + (f"  # {note}" if note else "")]
        lines += [f"{key} = {toml_value(value)}" for key, value in servo.items()]
    return "\n".join(lines) + "\n"


def load_puppet_config(path: str | Path) -> PuppetConfig:
    """Read and validate a puppet config; InputError (file:line: message) on any defect."""
    path = Path(path)
    return parse_puppet_config(read_text(path, "puppet config"), path)


def full_turn(model: ServoModel, zero_offset: int, direction: int = 1, gear_ratio: float = 1.0) -> tuple[float, float]:
    """(min_angle, max_angle) in degrees from rest of the servo's whole turn: the angles of ticks 0 and
    resolution − 1 about ``zero_offset``, θ = (tick − zero_offset) · 360° / (direction · gear_ratio · resolution)."""
    per_degree = direction * gear_ratio * model.resolution / 360.0
    ends = ((0 - zero_offset) / per_degree, (model.max_position - zero_offset) / per_degree)
    return min(ends), max(ends)


def _is_full_turn(servo: ServoConfig) -> bool:
    return servo.tick_limits == (0, servo.model.max_position)


def with_zero_offsets(text: str, path: Path, offsets: Mapping[int, int]) -> str:
    """``text`` with ``zero_offset`` of each servo id in ``offsets`` replaced, comments and layout kept.

    A servo whose limits are its whole turn (ticks 0 … resolution − 1, as ``kinrig puppet init`` gives a joint
    without a range) keeps its whole turn: its ``min_angle``/``max_angle`` become :func:`full_turn` about the
    new offset. Any other servo keeps its angle limits (InputError if they then leave the servo's ticks)."""
    config = parse_puppet_config(text, path)
    unknown = set(offsets) - set(config.ids)
    if unknown:
        raise KinrigError(f"{path}: no servo with id {', '.join(map(str, sorted(unknown)))}")
    lines = text.splitlines(keepends=True)
    _, starts = _table_lines(text)
    # edit from the last servo up so earlier line numbers stay valid
    for servo, start in reversed(list(zip(config.servos, starts, strict=True))):
        if servo.id not in offsets:
            continue
        number = _key_line(text, start, "zero_offset")
        assert number is not None and number != start  # parse_puppet_config requires zero_offset
        old = lines[number - 1]
        lines[number - 1] = re.sub(r"(zero_offset\s*=\s*)[-+0-9_]+", rf"\g<1>{int(offsets[servo.id])}", old, count=1)
        if _is_full_turn(servo):
            turn = full_turn(servo.model, int(offsets[servo.id]), servo.direction, servo.gear_ratio)
            for key, value in zip(("min_angle", "max_angle"), turn, strict=True):
                number = _key_line(text, start, key)
                if number is not None and number != start:
                    pattern = rf"({key}\s*=\s*)[-+0-9_.eE]+"
                    lines[number - 1] = re.sub(pattern, rf"\g<1>{value!r}", lines[number - 1], count=1)
    new_text = "".join(lines)
    # the edit must change exactly the offsets: re-parse and compare
    updated = parse_puppet_config(new_text, path)
    for before, after in zip(config.servos, updated.servos, strict=True):
        expected = offsets.get(before.id, before.zero_offset)
        if after.zero_offset != expected or after.id != before.id or after.dof != before.dof:
            raise KinrigError(f"{path}: could not rewrite zero_offset of servo {before.id}")
        if _is_full_turn(before) and before.id in offsets and not _is_full_turn(after):
            raise KinrigError(f"{path}: could not keep the whole turn of servo {before.id} (min_angle, max_angle)")
    return new_text


def write_zero_offsets(path: str | Path, offsets: Mapping[int, int]) -> PuppetConfig:
    """Write new zero offsets (id → tick) into the config file atomically; returns the new config.

    Raises InputError (and leaves the file alone) if a new offset makes a servo's limits leave 0…4095 (a servo
    given its whole turn keeps its whole turn: :func:`with_zero_offsets`).
    """
    path = Path(path)
    text = with_zero_offsets(read_text(path, "puppet config"), path, offsets)
    write_text_atomic(path, text)
    return parse_puppet_config(text, path)
