"""What the emulator is asked to serve: ids, models per id, and the faults to inject (``--faults`` text).

Fault keys (comma-separated ``key=value``):

========================  ==================================================================================
``drop=P``                each status reply is lost with probability P
``corrupt=P``             … sent with a flipped CRC bit
``late=P``, ``late_ms=MS``  … sent MS milliseconds late (default 50)
``seed=N``                seed of the random faults
``alert=ID@S[:BITS]``     at S seconds, servo ID raises Hardware Error Status BITS (default 0x20, overload)
``unplug=AT+FOR``         the port vanishes at AT seconds for FOR seconds (default 1)
``block=ID@S[+FOR]``      from S seconds (for FOR seconds, default: for good) servo ID's shaft is blocked: it
                          cannot move, and while its goal is away it draws stall current (heat, overload)
``obstacle=ID@S:TICK[:P]``  from S seconds an obstacle stands at Present Position TICK of servo ID: its shaft
                          cannot pass it; driven into it, the servo draws what its position loop asks (up to
                          the stall current); the obstacle presses back with P (0…1, default 0) of the stall
                          torque while the shaft touches it
``temp=ID@S:DEG``         at S seconds servo ID's temperature jumps to DEG °C (then follows the heat model)
``thermal=SECONDS``       thermal time constant of every servo (default 120; small values heat fast)
``overload_s=SECONDS``    time at stall current before the Overload Error (default 2)
========================  ==================================================================================
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from kinrig.core.errors import KinrigError
from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.config import PuppetConfig

DEFAULT_MODEL = "XL430-W250"
_EVENT = r"(\d+)@([\d.]+)"


@dataclass
class Faults:
    """What to break. ``drop``, ``corrupt`` and ``late`` apply to each status reply independently (drop, then
    corrupt, then late); ``lose`` to each instruction packet."""

    drop: float = 0.0
    corrupt: float = 0.0  # a flipped CRC bit
    late: float = 0.0  # sent ``late_ms`` after it was due
    late_ms: float = 50.0
    #: an instruction packet lost on its way to the servos (noise on the line: they see a bad CRC and drop it)
    lose: float = 0.0
    seed: int = 0
    alerts: list[tuple[float, int, int]] = field(default_factory=list)  # (seconds after start, id, bits)
    unplug_at: float | None = None  # seconds after start
    unplug_for: float = 1.0
    blocks: list[tuple[float, int, float | None]] = field(default_factory=list)  # (seconds, id, duration)
    temps: list[tuple[float, int, float]] = field(default_factory=list)  # (seconds, id, °C)
    obstacles: list[tuple[float, int, float, float]] = field(default_factory=list)  # (seconds, id, tick, press)
    thermal_s: float = 120.0
    overload_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "late", "lose"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise KinrigError(f"fault {name}={getattr(self, name)} must be a probability in [0, 1]")
        if self.drop + self.corrupt + self.late > 1.0:
            raise KinrigError("fault probabilities drop + corrupt + late must not exceed 1")
        if any(not 0.0 <= press <= 1.0 for *_, press in self.obstacles):
            raise KinrigError("fault obstacle: the press must be a share of the stall torque in [0, 1]")
        if self.thermal_s <= 0 or self.overload_s <= 0:
            raise KinrigError("faults thermal and overload_s must be positive")


_KNOWN = "drop, corrupt, late, late_ms, lose, seed, alert, unplug, block, obstacle, temp, thermal, overload_s"


def parse_faults(text: str) -> Faults:
    """``drop=0.1,corrupt=0.05,alert=3@2.5[:0x20],unplug=5+1,block=2@1+3,obstacle=2@0:2300:0.5,temp=4@1:75,…``
    → Faults."""
    faults = Faults()
    if not text.strip():
        return faults
    values: dict = {}
    alerts: list[tuple[float, int, int]] = []
    blocks: list[tuple[float, int, float | None]] = []
    temps: list[tuple[float, int, float]] = []
    obstacles: list[tuple[float, int, float, float]] = []
    for item in text.split(","):
        key, sep, value = item.strip().partition("=")
        try:
            if not sep:
                raise ValueError
            if key in ("drop", "corrupt", "late", "late_ms", "lose", "overload_s"):
                values[key] = float(value)
            elif key == "thermal":
                values["thermal_s"] = float(value)
            elif key == "seed":
                values[key] = int(value)
            elif key == "alert":
                match = re.fullmatch(_EVENT + r"(?::(0x[0-9a-fA-F]+|\d+))?", value)
                if not match:
                    raise ValueError
                bits = int(match.group(3), 0) if match.group(3) else m.HW_OVERLOAD
                alerts.append((float(match.group(2)), int(match.group(1)), bits))
            elif key == "block":
                match = re.fullmatch(_EVENT + r"(?:\+([\d.]+))?", value)
                if not match:
                    raise ValueError
                span = float(match.group(3)) if match.group(3) else None
                blocks.append((float(match.group(2)), int(match.group(1)), span))
            elif key == "obstacle":
                match = re.fullmatch(_EVENT + r":(-?[\d.]+)(?::([\d.]+))?", value)
                if not match:
                    raise ValueError
                press = float(match.group(4)) if match.group(4) else 0.0
                obstacles.append((float(match.group(2)), int(match.group(1)), float(match.group(3)), press))
            elif key == "temp":
                match = re.fullmatch(_EVENT + r":([\d.]+)", value)
                if not match:
                    raise ValueError
                temps.append((float(match.group(2)), int(match.group(1)), float(match.group(3))))
            elif key == "unplug":
                at, _, duration = value.partition("+")
                values["unplug_at"] = float(at)
                if duration:
                    values["unplug_for"] = float(duration)
            else:
                raise KeyError(key)
        except KeyError:
            raise KinrigError(f"--faults: unknown fault {key!r} (known: {_KNOWN})") from None
        except ValueError:
            example = "e.g. drop=0.1, alert=3@2.5, unplug=5+1, block=2@1+3, obstacle=2@0:2300, temp=4@1:75"
            raise KinrigError(f"--faults: cannot read {item.strip()!r} ({example})") from None
    return Faults(alerts=alerts, blocks=blocks, temps=temps, obstacles=obstacles, **values)


def format_faults(faults: Faults) -> str:
    """The ``--faults`` text of ``faults`` (inverse of :func:`parse_faults`)."""
    items = [f"drop={faults.drop!r}", f"corrupt={faults.corrupt!r}", f"late={faults.late!r}"]
    items += [f"late_ms={faults.late_ms!r}", f"lose={faults.lose!r}", f"seed={faults.seed}"]
    items += [f"thermal={faults.thermal_s!r}", f"overload_s={faults.overload_s!r}"]
    items += [f"alert={i}@{t!r}:{bits:#x}" for t, i, bits in faults.alerts]
    items += [f"block={i}@{t!r}" + (f"+{d!r}" if d is not None else "") for t, i, d in faults.blocks]
    items += [f"temp={i}@{t!r}:{deg!r}" for t, i, deg in faults.temps]
    items += [f"obstacle={i}@{t!r}:{tick!r}:{press!r}" for t, i, tick, press in faults.obstacles]
    if faults.unplug_at is not None:
        items.append(f"unplug={faults.unplug_at!r}+{faults.unplug_for!r}")
    return ",".join(items)


def parse_models(text: str) -> str | dict[int, str]:
    """``XM430-W350`` (every servo) or ``1-4=XM430-W350,5=XL430-W250`` (per id; others XL430-W250)."""
    if "=" not in text:
        m.model_by_name(text)  # KinrigError for an unknown model
        return text
    models: dict[int, str] = {}
    for item in text.split(","):
        ids, _, name = item.partition("=")
        m.model_by_name(name.strip())
        models.update({i: name.strip() for i in parse_ids(ids)})
    return models


def format_models(model: str | Mapping[int, str]) -> str:
    return model if isinstance(model, str) else ",".join(f"{i}={name}" for i, name in sorted(model.items()))


@dataclass(frozen=True)
class PuppetBus:
    """What emulates a puppet config: one servo per entry (its id and model), each at its zero offset (the
    rest pose), all at the config's baud rate (``EmulatedBus.for_config``, ``kinrig servo-sim --config``)."""

    ids: list[int]
    models: dict[int, str]
    positions: dict[int, float]
    baudrate: int

    @classmethod
    def of(cls, config: PuppetConfig) -> PuppetBus:
        return cls(
            ids=config.ids,
            models={s.id: s.model.name for s in config.servos},
            positions={s.id: float(s.zero_offset) for s in config.servos},
            baudrate=config.bus.baudrate,
        )


def parse_ids(text: str) -> list[int]:
    """``1-12`` or ``1,3,5-7`` → sorted ids (each 0…252)."""
    ids: set[int] = set()
    for part in text.split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not match:
            raise KinrigError(f"--ids: cannot read {part!r} (e.g. 1-12 or 1,3,5-7)")
        low, high = int(match.group(1)), int(match.group(2) or match.group(1))
        if low > high or high > p.MAX_ID:
            raise KinrigError(f"--ids: {part.strip()!r} is not a range within 0…{p.MAX_ID}")
        ids.update(range(low, high + 1))
    return sorted(ids)
