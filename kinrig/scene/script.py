"""Animation scripts for ``kinrig render``: where each IK handle's target is at each frame.

A script is a TOML file::

    # kinrig animation script
    seconds = 6            # length; frames = round(seconds * fps), at most 600 (the course's limit)
    fps = 15               # optional, default 15 (the course's animation format)

    [[move]]               # one table per motion; handles no move names stay at their rest position
    handle = 0             # which target: index in the character's handle list (its *IKJointIDs order) ...
    # joint = 15           # ... or the handle's joint id instead
    motion = "circle"      # circle | reach | wave
    radius = 0.08          # lengths are fractions of the character's size (its bounding-box diagonal)
    plane = "xz"           # two world axes: x to the right, y away from the camera, z up (upright model)
    period = 3.0           # seconds per turn

    [[move]]
    joint = 4
    motion = "reach"
    offset = [0.05, -0.1, 0.15]   # where to go, from the rest position, in character sizes
    start = 1.0            # seconds; default 0
    end = 3.0              # default: the end of the script; eased in and out (smoothstep)
    back = true            # optional: return to rest by ``end``

    [[move]]
    handle = 1
    motion = "wave"
    axis = "z"             # x | y | z, the direction of the swing
    amplitude = 0.05
    period = 1.0

Every motion starts at the rest position at its ``start`` (so a script begins in the rest pose) and moves
by the offsets

    circle:  r·(cos φ − 1, sin φ) in ``plane``,        φ = 2π (t − start) / period
    reach:   s(u)·offset,   s(u) = 3u² − 2u³,           u = (t − start) / (end − start) clamped to [0, 1]
             (with back: s(min(2u, 2 − 2u)))
    wave:    A sin(2π (t − start) / period) along ``axis``

between ``start`` and ``end`` (holding the last offset afterwards); moves of one handle add up.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinrig.core.errors import InputError
from kinrig.core.rig import Rig
from kinrig.io.textfile import read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

FPS = 15
MAX_FRAMES = 600
MOTIONS = ("circle", "reach", "wave")
AXIS = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Move:
    handle: int  # index in the handle list
    motion: str
    start: float
    end: float
    radius: float = 0.0
    plane: tuple[int, int] = (0, 2)
    period: float = 1.0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    back: bool = False
    axis: int = 2
    amplitude: float = 0.0

    def displacement(self, t: float) -> NDArray[np.float64]:
        """Offset from the rest position at time ``t`` seconds, in character sizes."""
        out = np.zeros(3)
        local = min(max(t, self.start), self.end) - self.start
        if self.motion == "circle":
            phase = 2.0 * math.pi * local / self.period
            out[self.plane[0]] = self.radius * (math.cos(phase) - 1.0)
            out[self.plane[1]] = self.radius * math.sin(phase)
        elif self.motion == "reach":
            u = local / (self.end - self.start) if self.end > self.start else 1.0
            u = min(2.0 * u, 2.0 - 2.0 * u) if self.back else u
            out[:] = (3.0 * u * u - 2.0 * u**3) * np.asarray(self.offset)
        else:
            out[self.axis] = self.amplitude * math.sin(2.0 * math.pi * local / self.period)
        return out


@dataclass(frozen=True)
class Script:
    seconds: float
    fps: int
    moves: tuple[Move, ...]

    @property
    def num_frames(self) -> int:
        return int(round(self.seconds * self.fps))

    def targets(self, frame: int, rest: NDArray[np.float64], size: float) -> NDArray[np.float64]:
        """(k, 3) target positions at ``frame``: the rest positions plus each move's displacement."""
        t = frame / self.fps
        out = np.array(rest, dtype=np.float64, copy=True)
        for move in self.moves:
            out[move.handle] += size * move.displacement(t)
        return out


def limb_lengths(rig: Rig) -> list[float]:
    """For each handle, the rest distance to its grandparent joint (its "limb"), in character sizes."""
    positions = rig.rest_joint_positions()
    lengths = []
    for joint in rig.handles:
        base = joint
        for _ in range(2):
            base = int(rig.parents[base]) if rig.parents[base] >= 0 else base
        lengths.append(float(np.linalg.norm(positions[joint] - positions[base])) / rig.size())
    return lengths


def demo_script(limbs: list[float], seconds: float = 6.0) -> Script:
    """The built-in animation (``--demo``): handle 0 on a circle, handle 1 reaching out and back, handle 2
    waving; each motion is sized to the handle's limb (``limbs``, from :func:`limb_lengths`)."""
    moves = [Move(0, "circle", 0.0, seconds, radius=0.2 * limbs[0], plane=(0, 2), period=seconds / 2)]
    if len(limbs) > 1:
        reach = 0.2 * limbs[1]
        moves.append(Move(1, "reach", 0.0, seconds, offset=(reach, -reach, reach), back=True))
    if len(limbs) > 2:
        moves.append(Move(2, "wave", 0.0, seconds, axis=0, amplitude=0.2 * limbs[2], period=seconds / 3))
    return Script(seconds, FPS, tuple(moves))


class _Reader:
    """Checks one table's fields, raising InputError naming the file and the field."""

    def __init__(self, path: Path, table: dict[str, Any], where: str) -> None:
        self.path, self.table, self.where = path, table, where

    def fail(self, message: str) -> InputError:
        return InputError(self.path, f"{self.where}{message}")

    def number(self, key: str, default: float | None = None, positive: bool = False) -> float:
        value = self.table.get(key, default)
        if value is None:
            raise self.fail(f"{key} is missing")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(f"{key} must be a number, not {value!r}")
        if positive and value <= 0:
            raise self.fail(f"{key} must be positive, not {value!r}")
        return float(value)


def load_script(path: str | Path, handles: list[int]) -> Script:
    """Read and check a script for a character whose handle joints are ``handles``."""
    path = Path(path)
    text = read_text(path, "animation script")
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(path, f"not valid TOML: {err}") from None
    return parse_script(table, handles, path)


def parse_script(table: dict[str, Any], handles: list[int], path: Path = Path("<script>")) -> Script:
    top = _Reader(path, table, "")
    unknown = set(table) - {"seconds", "fps", "move"}
    if unknown:
        raise top.fail(f"unknown key {sorted(unknown)[0]!r} (known: seconds, fps, move)")
    fps = top.number("fps", FPS, positive=True)
    if fps != int(fps):
        raise top.fail(f"fps must be a whole number, not {fps!r}")
    seconds = top.number("seconds", positive=True)
    frames = int(round(seconds * fps))
    if frames > MAX_FRAMES:
        raise top.fail(f"seconds = {seconds:g} at {int(fps)} fps is {frames} frames; the limit is {MAX_FRAMES}")
    entries = table.get("move", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise top.fail("move must be a list of [[move]] tables")
    moves = [_parse_move(path, entry, k + 1, handles, seconds) for k, entry in enumerate(entries)]
    return Script(seconds, int(fps), tuple(moves))


def _parse_move(path: Path, entry: dict[str, Any], number: int, handles: list[int], seconds: float) -> Move:
    read = _Reader(path, entry, f"move {number}: ")
    known = {
        "handle",
        "joint",
        "motion",
        "start",
        "end",
        "radius",
        "plane",
        "period",
        "offset",
        "back",
        "axis",
        "amplitude",
    }
    unknown = set(entry) - known
    if unknown:
        raise read.fail(f"unknown key {sorted(unknown)[0]!r}")
    if ("handle" in entry) == ("joint" in entry):
        raise read.fail("give exactly one of handle (index in the handle list) or joint (a handle's joint id)")
    if "handle" in entry:
        handle = entry["handle"]
        if not isinstance(handle, int) or isinstance(handle, bool) or not 0 <= handle < len(handles):
            raise read.fail(f"handle = {handle!r} is not an index 0..{len(handles) - 1} of the handles {handles}")
    else:
        joint = entry["joint"]
        if joint not in handles:
            raise read.fail(f"joint = {joint!r} is not one of the handle joints {handles}")
        handle = handles.index(joint)
    motion = entry.get("motion")
    if motion not in MOTIONS:
        raise read.fail(f"motion = {motion!r}: use one of {', '.join(MOTIONS)}")
    start = read.number("start", 0.0)
    end = read.number("end", seconds)
    if not 0.0 <= start < end:
        raise read.fail(f"start = {start:g} and end = {end:g} must satisfy 0 <= start < end")
    if motion == "circle":
        plane = entry.get("plane", "xz")
        if not (isinstance(plane, str) and len(plane) == 2 and set(plane) <= set(AXIS) and plane[0] != plane[1]):
            raise read.fail(f'plane = {plane!r}: two different axes among x, y, z, such as "xz"')
        return Move(
            handle,
            motion,
            start,
            end,
            radius=read.number("radius", positive=True),
            plane=(AXIS[plane[0]], AXIS[plane[1]]),
            period=read.number("period", positive=True),
        )
    if motion == "reach":
        offset = entry.get("offset")
        if not (isinstance(offset, list) and len(offset) == 3):
            raise read.fail(f"offset = {offset!r}: three numbers [dx, dy, dz]")
        values = tuple(_Reader(path, {"offset": v}, read.where).number("offset") for v in offset)
        back = entry.get("back", False)
        if not isinstance(back, bool):
            raise read.fail(f"back = {back!r}: true or false")
        return Move(handle, motion, start, end, offset=values, back=back)  # type: ignore[arg-type]
    axis = entry.get("axis", "z")
    if axis not in AXIS:
        raise read.fail(f"axis = {axis!r}: x, y or z")
    return Move(
        handle,
        motion,
        start,
        end,
        axis=AXIS[axis],
        amplitude=read.number("amplitude", positive=True),
        period=read.number("period", positive=True),
    )
