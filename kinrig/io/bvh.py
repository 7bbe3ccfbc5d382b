"""BVH motion capture files: the reader, and the :class:`Motion` it returns.

Format (Biovision Hierarchy). ``HIERARCHY``, then one ``ROOT name { … }`` block; each joint block holds
``OFFSET x y z`` (the joint's origin in its parent's frame, in the file's units), ``CHANNELS n c₁ … cₙ``
(any of ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``, in any order and number: 3 or 6 is
usual, on any joint), then child ``JOINT name { … }`` blocks or one ``End Site { OFFSET x y z }``. Then
``MOTION``, ``Frames: F``, ``Frame Time: dt`` (seconds) and F lines of channel values in block order
(angles in degrees). Tokens are separated by any whitespace (spaces, tabs, CR LF line ends).

``End Site`` blocks become joints without channels named ``<parent>_End`` (the tip of a head, a finger or a
toe: what a retargeter maps a head-top handle to), flagged in :attr:`Motion.end`. Every defect raises one
:class:`~kinrig.core.errors.InputError` ``file:line: message``. The world frames of every joint in every frame
are :mod:`kinrig.io.bvh_kinematics`'s.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import InputError
from kinrig.core.rotations import quat_to_matrix
from kinrig.io.bvh_kinematics import forward_kinematics
from kinrig.io.textfile import finite_number, is_number, read_text

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS
END_SUFFIX = "_End"


@dataclass
class Motion:
    """A BVH file: the skeleton (joints in file order, parents before children) and its channel values.

    ``values`` (F, C) holds the MOTION block as read (degrees, file units); joint j's channels are the
    columns ``first[j] : first[j] + len(channels[j])``.
    """

    path: Path
    names: list[str]
    parents: IntArray  # (J,) parent index, -1 for the root
    offsets: FloatArray  # (J, 3) OFFSET of each joint in its parent's frame
    channels: list[tuple[str, ...]]  # channel names of each joint, in file order
    first: IntArray  # (J,) first column of each joint's channels in ``values``
    end: list[bool]  # True for End Site joints
    frame_time: float  # seconds per frame
    values: FloatArray  # (F, C)

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        """The index of joint ``name`` (ValueError if none)."""
        return self.names.index(name)

    def forward(self, frames: slice | IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """(positions (F, J, 3), rotations (F, J, 3, 3)): world frames of every joint in every frame
        (``frames`` selects some; default all)."""
        positions, rotations, _ = self.kinematics(frames)
        return positions, quat_to_matrix(rotations, normalise=False)

    def kinematics(self, frames: slice | IntArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(positions (F, J, 3), rotations (F, J, 4), local rotations (F, J, 4)): :meth:`forward` with the
        world rotations as unit quaternions (w, x, y, z), and each joint's rotation in its parent's frame (the
        product of its rotation channels), a unit quaternion too."""
        values = self.values if frames is None else self.values[frames]
        positions, rotations, local = forward_kinematics(self.parents, self.offsets, self.channels, self.first, values)
        assert rotations is not None
        return positions, rotations, local

    def positions_and_local(self, frames: slice | IntArray | None = None) -> tuple[FloatArray, FloatArray]:
        """(positions (F, J, 3), local rotations (F, J, 4)): :meth:`kinematics` without the world rotations
        (what retargeting reads)."""
        values = self.values if frames is None else self.values[frames]
        positions, _, local = forward_kinematics(
            self.parents, self.offsets, self.channels, self.first, values, world=False
        )
        return positions, local

    def rest(self) -> FloatArray:
        """(J, 3) joint positions with every channel zero (the skeleton as its OFFSETs draw it)."""
        zero = np.zeros((1, self.values.shape[1]))
        return forward_kinematics(self.parents, self.offsets, self.channels, self.first, zero, world=False)[0][0]


class _Tokens:
    """Whitespace-separated tokens with their line numbers, read one at a time."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.items = [(token, number) for number, line in enumerate(lines, start=1) for token in line.split()]
        self.at = 0
        self.last_line = max(len(lines), 1)

    def error(self, message: str, line: int | None = None) -> InputError:
        return InputError(self.path, message, line if line is not None else self.line())

    def line(self) -> int:
        return self.items[self.at][1] if self.at < len(self.items) else self.last_line

    def peek(self) -> str | None:
        return self.items[self.at][0] if self.at < len(self.items) else None

    def next(self, what: str) -> str:
        if self.at >= len(self.items):
            raise self.error(f"file ends where {what} was expected")
        token = self.items[self.at][0]
        self.at += 1
        return token

    def expect(self, word: str) -> None:
        line = self.line()
        token = self.next(repr(word))
        if token != word:
            raise self.error(f"expected {word!r}, found {token!r}", line)

    def number(self, what: str) -> float:
        line = self.line()
        return finite_number(self.next(what), what, self.path, line)


def read_bvh(path: str | Path) -> Motion:
    """Read a BVH file (module docstring); every defect is one :class:`InputError` with its line."""
    path = Path(path)
    text = read_text(path, "BVH file")
    lines = _lines(text)  # one at a time: a long capture's lines as strings would outweigh its values
    header: list[str] = []
    for line in lines:
        if line.split()[:1] == ["MOTION"]:
            break
        header.append(line)
    else:
        raise InputError(path, "no MOTION section (a BVH file has HIERARCHY, then MOTION)", len(header) or None)
    motion_line = len(header)
    tokens = _Tokens(path, header)
    skeleton = _Skeleton()
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    _joint(tokens, skeleton, -1)
    if tokens.peek() is not None:
        raise tokens.error(f"expected MOTION after the ROOT block, found {tokens.peek()!r} (one ROOT per file)")
    frame_time, values = _motion(path, lines, motion_line, sum(len(c) for c in skeleton.channels))
    return Motion(
        path=path,
        names=skeleton.names,
        parents=np.array(skeleton.parents, dtype=np.int64),
        offsets=np.array(skeleton.offsets, dtype=np.float64).reshape(-1, 3),
        channels=skeleton.channels,
        first=np.array(skeleton.first, dtype=np.int64),
        end=skeleton.end,
        frame_time=frame_time,
        values=values,
    )


class _Skeleton:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.first: list[int] = []
        self.end: list[bool] = []
        self.columns = 0

    def add(self, name: str, parent: int, offset: list[float], channels: tuple[str, ...], end: bool) -> int:
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append(offset)
        self.channels.append(channels)
        self.first.append(self.columns)
        self.end.append(end)
        self.columns += len(channels)
        return len(self.names) - 1


def _offset(tokens: _Tokens) -> list[float]:
    tokens.expect("OFFSET")
    return [tokens.number(f"OFFSET {axis}") for axis in "xyz"]


def _joint(tokens: _Tokens, skeleton: _Skeleton, parent: int) -> None:
    """One ROOT/JOINT block (its keyword already read): name, '{', OFFSET, CHANNELS, children, '}'."""
    line = tokens.line()
    name = tokens.next("a joint name")
    if name == "{":
        raise tokens.error("the joint has no name", line)
    if name in skeleton.names:
        raise tokens.error(f"joint name {name!r} is used twice", line)
    tokens.expect("{")
    offset = _offset(tokens)
    channels: tuple[str, ...] = ()
    if tokens.peek() == "CHANNELS":
        tokens.next("CHANNELS")
        count_line = tokens.line()
        count = tokens.number("the channel count")
        if count != int(count) or not 0 <= count <= 6:
            raise tokens.error(f"channel count must be 0 to 6, got {count:g}", count_line)
        names = []
        for _ in range(int(count)):
            channel_line = tokens.line()
            channel = tokens.next("a channel name")
            if channel not in CHANNELS:
                raise tokens.error(f"unknown channel {channel!r}; expected one of {', '.join(CHANNELS)}", channel_line)
            if channel in names:
                raise tokens.error(f"channel {channel} is given twice", channel_line)
            names.append(channel)
        channels = tuple(names)
    index = skeleton.add(name, parent, offset, channels, False)
    while True:
        line = tokens.line()
        word = tokens.next("'}' closing joint " + repr(name))
        if word == "}":
            return
        if word == "JOINT":
            _joint(tokens, skeleton, index)
        elif word == "End":
            tokens.expect("Site")
            tokens.expect("{")
            tip = _offset(tokens)
            tokens.expect("}")
            tip_name = name + END_SUFFIX
            while tip_name in skeleton.names:
                tip_name += "_"
            skeleton.add(tip_name, index, tip, (), True)
        else:
            raise tokens.error(f"expected JOINT, End Site or '}}' in joint {name!r}, found {word!r}", line)


def _lines(text: str) -> Iterator[str]:
    """The lines of ``text`` (line ends ``\\n``), one at a time, as ``text.splitlines()`` has them."""
    start, size = 0, len(text)
    while start < size:
        end = text.find("\n", start)
        if end < 0:
            yield text[start:]
            return
        yield text[start:end]
        start = end + 1


def _motion(path: Path, lines: Iterator[str], start: int, columns: int) -> tuple[float, FloatArray]:
    """(frame time, values (F, columns)) from the MOTION section: ``lines`` the lines after it, ``start`` its
    line index (0-based).

    The frame lines are split and parsed one at a time into the (F, C) array: nothing per token is kept (a
    long capture's tokens as Python strings would take several times the array's memory)."""
    rest = ((n, line) for n, line in enumerate(lines, start=start + 2) if line.strip())
    head = [(n, line.split()) for n, line in itertools.islice(rest, 2)]
    if len(head) < 2:
        raise InputError(path, "MOTION needs 'Frames: F' and 'Frame Time: dt' lines", start + 1)
    (frames_line, frames_fields), (time_line, time_fields) = head
    if frames_fields[0] != "Frames:" or len(frames_fields) != 2:
        raise InputError(path, f"expected 'Frames: F', found {' '.join(frames_fields)!r}", frames_line)
    try:
        count = int(frames_fields[1])
    except ValueError:
        raise InputError(path, f"frame count {frames_fields[1]!r} is not an integer", frames_line) from None
    if count < 1:
        raise InputError(path, f"frame count must be at least 1, got {count}", frames_line)
    if time_fields[:2] != ["Frame", "Time:"] or len(time_fields) != 3:
        raise InputError(path, f"expected 'Frame Time: dt', found {' '.join(time_fields)!r}", time_line)
    try:
        frame_time = float(time_fields[2])
    except ValueError:
        raise InputError(path, f"frame time {time_fields[2]!r} is not a number", time_line) from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(path, f"frame time must be a positive number of seconds, got {time_fields[2]}", time_line)
    values = np.empty((count, columns))
    row, where = 0, time_line
    for number, line in rest:
        where = number
        if row == count:  # more lines than frames: count them for the message (ending at the last)
            more = [number for number, _ in rest]
            row, where = row + 1 + len(more), more[-1] if more else number
            break
        fields = line.split()
        if len(fields) != columns:
            raise InputError(
                path, f"frame {row} has {len(fields)} values, the hierarchy has {columns} channels", number
            )
        try:
            values[row] = [float(v) for v in fields]
        except ValueError:
            bad = next(v for v in fields if not is_number(v))
            raise InputError(path, f"frame {row}: {bad!r} is not a number", number) from None
        if not np.isfinite(values[row]).all():
            raise InputError(path, f"frame {row} has a non-finite value", number)
        row += 1
    if row != count:
        raise InputError(path, f"'Frames: {count}' but {row} frame lines follow", where)
    return frame_time, values
