"""BVH motion capture files: the reader, and forward kinematics of every frame at once.

Format (Biovision Hierarchy). ``HIERARCHY``, then one ``ROOT name { … }`` block; each joint block holds
``OFFSET x y z`` (the joint's origin in its parent's frame, in the file's units), ``CHANNELS n c₁ … cₙ``
(any of ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``, in any order and number: 3 or 6 is
usual, on any joint), then child ``JOINT name { … }`` blocks or one ``End Site { OFFSET x y z }``. Then
``MOTION``, ``Frames: F``, ``Frame Time: dt`` (seconds) and F lines of channel values in block order
(angles in degrees). Tokens are separated by any whitespace (spaces, tabs, CR LF line ends).

Forward kinematics. A joint's local rotation is the product of its rotation channels **in the order they are
listed**, the first leftmost (intrinsic rotations: for ``Zrotation Yrotation Xrotation``,
``R = R_z(θz) · R_y(θy) · R_x(θx)``); its local translation is ``OFFSET`` plus its position channels (zero
without them). World frames follow parent first::

    R_j = R_parent · R_local,    p_j = p_parent + R_parent · t_local.

:meth:`Motion.forward` computes this for all frames at once, all joints of one depth at a time, with the
rotations as unit quaternions (products and rotations of whole (J, F) arrays of components: 4 numbers a
rotation instead of 9, and no small-matrix products); only the world rotations :meth:`Motion.forward` returns
become matrices. The joints are put in depth order once per skeleton, so one depth's joints are a slice of
the component arrays (views, not gathers and scatters), and the local rotations of all joints with the same
channel axes are built together (in place where they fill consecutive slots, the usual case); End Sites
come last, all in one step. Products are written in place (``out=``) and there are few large temporaries
(a fresh page of a large array is a page fault, ~a third of the time here). The walk's 524 frames of 38
joints: :meth:`Motion.kinematics` ~2.7 ms and :meth:`Motion.positions_and_local` (no world rotations put
into file order) ~2.4 ms, against ~4.4 ms of the per-depth gather-and-scatter version before it (best of
100, interleaved in one process, on this shared 2-core machine; 1.8 ms against 2.8 ms where malloc keeps
its pages) and ~10 ms with (F, 3, 3) matrix products. Of that, cos and sin of the 47,000 half angles are
~0.35 ms, and each depth's ~60 small array operations (~2,000 numbers each) most of the rest.

``End Site`` blocks become joints without channels named ``<parent>_End`` (the tip of a head, a finger or a
toe: what a retargeter maps a head-top handle to), flagged in :attr:`Motion.end`. Every defect raises one
:class:`~kinrig.core.errors.InputError` ``file:line: message``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import InputError
from kinrig.io.textfile import is_number, read_text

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
        return positions, quaternion_matrices(rotations)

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
        (what retargeting reads; putting them into frame-major file order is a tenth of the FK's time)."""
        values = self.values if frames is None else self.values[frames]
        positions, _, local = forward_kinematics(
            self.parents, self.offsets, self.channels, self.first, values, world=False
        )
        return positions, local

    def rest(self) -> FloatArray:
        """(J, 3) joint positions with every channel zero (the skeleton as its OFFSETs draw it)."""
        zero = np.zeros((1, self.values.shape[1]))
        return forward_kinematics(self.parents, self.offsets, self.channels, self.first, zero, world=False)[0][0]


def axis_rotations(axis: int, degrees: FloatArray) -> FloatArray:
    """(F, 3, 3) right-handed rotations about axis 0/1/2 (x/y/z) by ``degrees`` (F,)."""
    angle = np.radians(degrees)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((angle.size, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the rotation turns: (y, z), (z, x), (x, y)
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def quaternion_matrices(quaternions: FloatArray) -> FloatArray:
    """(..., 3, 3) rotation matrices of unit quaternions (..., 4) (w, x, y, z)."""
    w, x, y, z = np.moveaxis(quaternions, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    rows = [
        [1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


#: q = a ⊗ b component by component, each a sum of terms (index into a, index into b, sign) in the order of
#: w = a_w b_w − a_x b_x − a_y b_y − a_z b_z (and x, y, z as in quaternion algebra), so that it rounds as written
_PRODUCT = (
    ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
    ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
    ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
    ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)),
)


@dataclass(frozen=True)
class _Plan:
    """How the FK of one skeleton runs. Slots: the joints in depth order (the joints of one depth are a
    slice), then the leaves without rotation channels (End Sites: their frames follow from their parents'
    once the rest is known, all in one step); the joints with rotation channels grouped by their axes."""

    order: IntArray  # (J,) slot -> file joint
    roots: int  # slots 0 .. roots - 1 hold the joints of depth 0
    #: each step after the roots: (first slot, end slot, its joints' parents: a slice of slots where they are
    #: consecutive, else their slots, and whether no joint of it has rotation channels)
    levels: list[tuple[int, int, slice | IntArray, bool]]
    groups: list[tuple[tuple[int, ...], IntArray, IntArray]]  # (axes, slots, columns (turns, joints))
    fixed: IntArray  # slots of the joints without rotation channels
    positions: list[tuple[int, int, int]]  # (axis, slot, column) of each position channel


@lru_cache(maxsize=16)
def _plan(parents: tuple[int, ...], channels: tuple[tuple[str, ...], ...], first: tuple[int, ...]) -> _Plan:
    count = len(parents)
    depth = [0] * count
    for j, parent in enumerate(parents):  # parents come first in a BVH file
        depth[j] = depth[parent] + 1 if parent >= 0 else 0
    rotating = [any(name.endswith("rotation") for name in names) for names in channels]
    parent_of_some = {parent for parent in parents if parent >= 0}
    tail = [j for j in range(count) if depth[j] > 0 and not rotating[j] and j not in parent_of_some]
    chain = sorted(set(range(count)) - set(tail), key=lambda j: (depth[j], j))
    order = np.array(chain + tail, dtype=np.int64)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(count)
    parent_array = np.array(parents, dtype=np.int64)

    def step(start: int, stop: int) -> tuple[int, int, slice | IntArray, bool]:
        parent_slots = inverse[parent_array[order[start:stop]]]
        low = int(parent_slots[0])
        consecutive = np.array_equal(parent_slots, np.arange(low, low + stop - start))
        parents_at = slice(low, low + stop - start) if consecutive else parent_slots  # a slice: views, no gathers
        return start, stop, parents_at, not any(rotating[j] for j in order[start:stop].tolist())

    chain_depth = [depth[j] for j in chain]
    roots = chain_depth.count(0)
    levels = [
        step(chain_depth.index(level), len(chain_depth) - chain_depth[::-1].index(level))
        for level in range(1, max(chain_depth, default=0) + 1)
    ]
    if tail:
        levels.append(step(len(chain), count))
    members: dict[tuple[int, ...], list[tuple[int, list[int]]]] = {}  # axes -> (slot, their columns)
    positions, fixed = [], []
    for slot, j in enumerate(order.tolist()):
        axes, columns = [], []
        for k, name in enumerate(channels[j]):
            if name.endswith("rotation"):
                axes.append("XYZ".index(name[0]))
                columns.append(first[j] + k)
            else:
                positions.append(("XYZ".index(name[0]), slot, first[j] + k))
        if axes:
            members.setdefault(tuple(axes), []).append((slot, columns))
        else:
            fixed.append(slot)
    groups = [
        (axes, np.array([slot for slot, _ in group]), np.array([columns for _, columns in group]).T)
        for axes, group in members.items()
    ]
    return _Plan(order, roots, levels, groups, np.array(fixed, dtype=np.int64), positions)


def _local_rotations(plan: _Plan, values: FloatArray) -> FloatArray:
    """(4, J, F) each joint's rotation (in depth order) in its parent's frame as unit quaternions: the
    product of its rotation channels in listed order, built as q ← q ⊗ (cos ½θ, sin ½θ · e_k) for each
    listed channel (axis e_k, angle θ), for all joints with the same channel axes at once: with (k, i, j)
    cyclic, w ← w c − q_k s, q_k ← q_k c + w s, q_i ← q_i c + q_j s, q_j ← q_j c − q_i s (c, s of ½θ)."""
    frames = values.shape[0]
    local = np.empty((4, plan.order.size, frames))
    local[:, plan.fixed] = 0.0
    local[0, plan.fixed] = 1.0
    scale = math.radians(1.0) / 2  # ½θ = radians(θ) / 2, exactly
    for axes, slots, columns in plan.groups:
        low = int(slots[0])
        in_place = np.array_equal(slots, np.arange(low, low + slots.size))  # the usual case: one group
        q = local[:, low : low + slots.size] if in_place else np.empty((4, slots.size, frames))
        c, t1, t2 = np.empty((3, slots.size, frames))
        for turn, k in enumerate(axes):
            half = np.multiply(values.T[columns[turn]], scale)
            i, j = (k + 1) % 3 + 1, (k + 2) % 3 + 1
            w, qk, qi, qj = q[0], q[k + 1], q[i], q[j]
            if turn == 0:  # q is 1: the product is the channel's own quaternion
                np.cos(half, out=w)
                np.sin(half, out=qk)
                qi[:] = 0.0
                qj[:] = 0.0
                continue
            np.cos(half, out=c)
            s = np.sin(half, out=half)
            np.multiply(w, s, out=t1)
            np.multiply(qk, s, out=t2)
            w *= c
            w -= t2  # w c − q_k s
            qk *= c
            qk += t1  # q_k c + w s
            np.multiply(qi, s, out=t1)
            np.multiply(qj, s, out=t2)
            qi *= c
            qi += t2  # q_i c + q_j s
            qj *= c
            qj -= t1  # q_j c − q_i s
        if not in_place:
            local[:, slots] = q
    return local


def forward_kinematics(
    parents: IntArray,
    offsets: FloatArray,
    channels: list[tuple[str, ...]],
    first: IntArray,
    values: FloatArray,
    world: bool = True,
) -> tuple[FloatArray, FloatArray | None, FloatArray]:
    """World positions (F, J, 3) and rotations (None unless ``world``), and local rotations, as unit
    quaternions (F, J, 4) (w, x, y, z), for channel ``values`` (F, C) (module docstring), all joints of one
    depth at once:
    q_j = q_parent ⊗ q_local, p_j = p_parent + R(q_parent) t_local, t_local the OFFSET plus the position
    channels. The joints are put in depth order once, so that each depth's joints are a slice."""
    plan = _plan(tuple(parents.tolist()), tuple(channels), tuple(first.tolist()))
    frames, joints, roots = values.shape[0], plan.order.size, plan.roots
    local = _local_rotations(plan, values)
    rest = offsets[plan.order].T[:, :, None]  # (3, J, 1)
    moving = any(slot >= roots for _, slot, _ in plan.positions)
    translations = np.repeat(rest, frames, axis=2) if moving else rest  # (3, J, F or 1)
    positions = np.empty((3, joints, frames))
    positions[:, :roots] = rest[:, :roots]
    for axis, slot, column in plan.positions:
        (positions if slot < roots else translations)[axis, slot] += values[:, column]
    rotations = np.empty((4, joints, frames))  # world rotations
    rotations[:, :roots] = local[:, :roots]
    doubled = 2 * translations  # c = 2 v × t = v × 2t, exactly
    width = max((stop - start for start, stop, _, _ in plan.levels), default=0)
    scratch, cross = np.empty((width, frames)), np.empty((3, width, frames))
    for start, stop, parent_slots, fixed in plan.levels:
        n = stop - start
        a, p = rotations[:, parent_slots], positions[:, parent_slots]  # views where the parents are consecutive
        aw, ax, ay, az = a
        q = rotations[:, start:stop]
        if fixed:  # no rotation channels: q = a ⊗ 1 = a
            q[...] = a
        else:
            tmp = scratch[:n]
            for row, terms in enumerate(_PRODUCT):
                out = q[row]
                (i, j, _), *others = terms
                np.multiply(a[i], local[j, start:stop], out=out)
                for i, j, sign in others:
                    np.multiply(a[i], local[j, start:stop], out=tmp)
                    (np.add if sign > 0 else np.subtract)(out, tmp, out=out)
        # R(a) t = t + w c + v × c with c = 2 v × t
        tmp = scratch[:n]
        tx, ty, tz = translations[:, start:stop]
        sx, sy, sz = doubled[:, start:stop]
        cx, cy, cz = cross[:, :n]
        np.subtract(np.multiply(ay, sz, out=cx), np.multiply(az, sy, out=tmp), out=cx)
        np.subtract(np.multiply(az, sx, out=cy), np.multiply(ax, sz, out=tmp), out=cy)
        np.subtract(np.multiply(ax, sy, out=cz), np.multiply(ay, sx, out=tmp), out=cz)
        for out, t, parent, c0, c1, v1, c2, v2 in (
            (positions[0, start:stop], tx, p[0], cx, cz, ay, cy, az),
            (positions[1, start:stop], ty, p[1], cy, cx, az, cz, ax),
            (positions[2, start:stop], tz, p[2], cz, cy, ax, cx, ay),
        ):
            np.add(t, np.multiply(aw, c0, out=tmp), out=out)
            np.add(out, np.multiply(v1, c1, out=tmp), out=out)
            np.subtract(out, np.multiply(v2, c2, out=tmp), out=out)
            np.add(parent, out, out=out)

    def frame_major(array: FloatArray) -> FloatArray:
        out = np.empty((frames, joints, array.shape[0]))
        out.transpose(2, 1, 0)[:, plan.order] = array  # back to file order: a scatter, no temporary
        return out

    return frame_major(positions), frame_major(rotations) if world else None, frame_major(local)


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
        token = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise self.error(f"{what}: {token!r} is not a number", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what}: {token!r} is not finite", line)
        return value


def read_bvh(path: str | Path) -> Motion:
    """Read a BVH file (module docstring); every defect is one :class:`InputError` with its line."""
    path = Path(path)
    lines = read_text(path, "BVH file").splitlines()
    motion_line = next((n for n, line in enumerate(lines) if line.split()[:1] == ["MOTION"]), None)
    if motion_line is None:
        raise InputError(path, "no MOTION section (a BVH file has HIERARCHY, then MOTION)", len(lines) or None)
    tokens = _Tokens(path, lines[:motion_line])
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


def _motion(path: Path, lines: list[str], start: int, columns: int) -> tuple[float, FloatArray]:
    """(frame time, values (F, columns)) from the MOTION section; ``start`` is its line index (0-based)."""
    rest = [(n + 1, line.split()) for n, line in enumerate(lines) if n > start]
    rest = [(n, fields) for n, fields in rest if fields]
    if len(rest) < 2:
        raise InputError(path, "MOTION needs 'Frames: F' and 'Frame Time: dt' lines", start + 1)
    (frames_line, frames_fields), (time_line, time_fields) = rest[0], rest[1]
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
    data = rest[2:]
    if len(data) != count:
        where = data[-1][0] if data else time_line
        raise InputError(path, f"'Frames: {count}' but {len(data)} frame lines follow", where)
    values = np.empty((count, columns))
    for row, (number, fields) in enumerate(data):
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
    return frame_time, values
