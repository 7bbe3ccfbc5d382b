"""Motion clips: poses over time, in the one CSV format kinrig reads and writes.

A clip file (``#`` lines are comments; blank lines are skipped)::

    # kinrig clip 1
    # character: critter                   the bundle it was made for (optional; see below)
    # fps: 15                              frame rate (optional; absent for irregular times)
    # any other comment line: free-form metadata, kept in order (e.g. a retargeting report)
    t,root_tx,root_ty,root_tz,joint_0_x,joint_0_y,joint_0_z,...
    0.000000,0.0,1.02,0.0,3.000000,-1.500000,0.000000,...

Columns: ``t`` first (seconds, strictly increasing), then any DOFs of the model, each
``joint_<i>_<axis>`` (rig joint i's Euler angle about that axis) or a hinge's own name, in **degrees**,
the same angle as the model's qpos (the rest pose is the bundle's rest Euler angles, not zero). DOFs without a
column stay at rest. Optional ``root_tx, root_ty, root_tz``: the root joint's translation (model units, the
bundle's own frame: it replaces the root's rest translation), for clips that move the whole character.
Optional ``root_rx, root_ry, root_rz`` (a robot's clip): the orientation of a **free root joint** in the world, as
Euler angles in degrees in rotate order xyz, R = R_z(rz) · R_y(ry) · R_x(rx) (x acts first;
:func:`~kinrig.core.rotations.euler_matrix`), written continuous from row to row (unwrapped, so rz may pass
±180°); a model without a free root ignores them, a clip without them keeps the posture's orientation. A
bundle's root turns through its own ``joint_0_*`` columns. Between rows poses are interpolated linearly (Euler
angles and translation). ``kinrig puppet --play`` reads the same files.

The ``character`` line names the bundle the clip was made for: ``critter`` for the bundled character, any other
by the path it was given by (relative: to the folder the command ran in); :func:`clip_character` finds it again
(:func:`kinrig.io.paths.character_name` and :func:`kinrig.io.paths.named_character`).

Reading checks the clip against a model: unknown or repeated columns, non-increasing times, a non-number,
NaN or infinity, and angles outside a joint's limits (beyond :data:`LIMIT_SLACK_DEG`) each raise one
:class:`~kinrig.core.errors.InputError` ``file:line: message``. Writing is atomic.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import InputError, KinrigError
from kinrig.core.naming import RigIndex, dof_hinge, dof_name
from kinrig.core.pose import rest_qpos
from kinrig.core.rotations import AXES, euler_angles, euler_to_quat, quat_to_matrix
from kinrig.io.atomic import atomic_open
from kinrig.io.paths import character_name, named_character
from kinrig.io.textfile import is_number, read_text

FORMAT_LINE = "kinrig clip 1"
ROOT_COLUMNS = ("root_tx", "root_ty", "root_tz")
#: A free root's orientation, Euler degrees in :data:`ROOT_ORDER` (module docstring).
ROOT_ROTATION_COLUMNS = ("root_rx", "root_ry", "root_rz")
ROOT_ORDER = "xyz"
#: Angles may leave a joint's range by this much (degrees): the rounding of a written clip (1e-6°).
LIMIT_SLACK_DEG = 1e-5
_ANGLE_DIGITS = 6  # decimals of the degrees written: 1e-6° moves a 1 m limb's tip by 2e-8 m
_RESERVED = ("character", "fps")
WRITE_ROWS = 1024  # rows formatted at a time by Clip.write


@dataclass(frozen=True, eq=False)
class Clip:
    """A clip bound to one model: ``qpos[k]`` is the whole qpos at ``times[k]`` (DOFs without a column at rest).

    ``dofs`` are the column names the clip drives and ``addresses`` their qpos addresses; ``root`` (T, 3) is
    the root joint's translation in the bundle's frame, or None; ``root_euler`` (T, 3) a free root's orientation
    (radians, :data:`ROOT_ORDER`, continuous over time), or None; ``metadata`` the free comment lines.
    """

    times: FloatArray  # (T,) seconds, strictly increasing
    qpos: FloatArray  # (T, nq) radians
    dofs: tuple[str, ...]
    addresses: IntArray  # (D,)
    root: FloatArray | None = None  # (T, 3) model units
    character: str | None = None
    fps: float | None = None
    metadata: tuple[str, ...] = field(default=())
    root_euler: FloatArray | None = None  # (T, 3) radians

    @property
    def num_frames(self) -> int:
        return int(self.times.size)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def at(self, t: float) -> FloatArray:
        """The qpos at time ``t`` (clamped to the clip), interpolated linearly between frames."""
        return _interpolate(self.times, self.qpos, np.array([t]))[0]

    def root_at(self, t: float) -> FloatArray | None:
        """The root translation at time ``t`` (None if the clip has no root columns)."""
        return None if self.root is None else _interpolate(self.times, self.root, np.array([t]))[0]

    def root_euler_at(self, t: float) -> FloatArray | None:
        """The free root's Euler angles (radians) at time ``t`` (None if the clip has no rotation columns)."""
        return None if self.root_euler is None else _interpolate(self.times, self.root_euler, np.array([t]))[0]

    def root_quats(self) -> FloatArray | None:
        """(T, 4) the free root's orientation (w, x, y, z) at each frame, None without rotation columns."""
        return None if self.root_euler is None else euler_to_quat(self.root_euler, ROOT_ORDER)

    def apply(
        self, data: mujoco.MjData, k: int, model: mujoco.MjModel | None = None, up: FloatArray | None = None
    ) -> None:
        """Write frame ``k`` into ``data.qpos``; with root columns and ``model``, also move the root body there:
        ``model.body_pos[root] = up · root[k]`` (``up``: the turn the model is shown with, default I; the
        viewer's y-up characters are turned). Run ``mj_kinematics`` afterwards."""
        data.qpos[:] = self.qpos[k]
        if self.root is not None and model is not None:
            _move_root(model, self.root[k], up)

    def apply_at(
        self, data: mujoco.MjData, t: float, model: mujoco.MjModel | None = None, up: FloatArray | None = None
    ) -> None:
        """:meth:`apply` at time ``t``, interpolated between frames (clamped to the clip): for playback."""
        data.qpos[:] = self.at(t)
        root = self.root_at(t)
        if root is not None and model is not None:
            _move_root(model, root, up)

    def resample(self, fps: float) -> Clip:
        """The clip at ``fps`` frames a second from its first time, up to its end (a frame within 1/1000 of an
        interval past the end counts: written times are rounded to 1e-6 s). A clip already on that grid keeps its
        frames as they are."""
        if not (math.isfinite(fps) and fps > 0):
            raise KinrigError(f"fps must be > 0, got {fps}")
        count = int(math.floor(self.duration * fps + 1e-3)) + 1
        times = self.times[0] + np.arange(count) / fps
        if count == self.num_frames and np.abs(times - self.times).max() <= 2e-6:
            return replace(self, times=times, fps=float(fps))  # on that grid already (up to the 1e-6 s rounding)
        root = None if self.root is None else _interpolate(self.times, self.root, times)
        euler = None if self.root_euler is None else _interpolate(self.times, self.root_euler, times)
        qpos = _interpolate(self.times, self.qpos, times)
        return replace(self, times=times, qpos=qpos, root=root, root_euler=euler, fps=float(fps))

    def degrees(self) -> FloatArray:
        """(T, D) the DOF columns in degrees, as written."""
        return np.degrees(self.qpos[:, self.addresses])

    def text(self) -> str:
        """The clip as file text (module docstring)."""
        return "".join(self._text_parts())

    def write(self, path: str | Path) -> None:
        """Write the clip to ``path`` atomically, :data:`WRITE_ROWS` rows at a time (a long clip's whole text,
        and its rows as Python numbers, are never all in memory)."""
        with atomic_open(path) as handle:
            for part in self._text_parts():
                handle.write(part)

    def _text_parts(self) -> Iterator[str]:
        """The file text in pieces: the header, then the rows, :data:`WRITE_ROWS` at a time."""
        lines = [f"# {FORMAT_LINE}"]
        if self.character:
            lines.append(f"# character: {self.character}")
        if self.fps is not None:
            lines.append(f"# fps: {self.fps:g}")
        lines += [f"# {line}" if line else "#" for line in self.metadata]
        columns = [
            "t",
            *(ROOT_COLUMNS if self.root is not None else ()),
            *(ROOT_ROTATION_COLUMNS if self.root_euler is not None else ()),
            *self.dofs,
        ]
        lines.append(",".join(columns))
        yield "\n".join(lines) + "\n"
        formats = ["%.6f", *(["%.9g"] * 3 if self.root is not None else [])]
        formats += [f"%.{_ANGLE_DIGITS}f"] * ((3 if self.root_euler is not None else 0) + len(self.dofs))
        row = ",".join(formats)
        for start in range(0, self.num_frames, WRITE_ROWS):
            rows = slice(start, start + WRITE_ROWS)
            values = [self.times[rows, None]]
            if self.root is not None:
                values.append(self.root[rows])
            if self.root_euler is not None:
                values.append(np.degrees(self.root_euler[rows]))
            values.append(np.degrees(self.qpos[rows][:, self.addresses]))
            yield "".join(row % tuple(r) + "\n" for r in np.hstack(values).tolist())

    def with_metadata(self, *lines: str) -> Clip:
        return replace(self, metadata=(*self.metadata, *lines))


def root_body(model: mujoco.MjModel) -> int:
    """Body id of the rig's root joint: the one body under the world that is not a mocap target."""
    roots = np.flatnonzero((model.body_parentid == 0) & (model.body_mocapid < 0))
    roots = roots[roots > 0]  # the world body is its own parent
    if roots.size != 1:
        raise KinrigError(f"the model has {roots.size} root bodies under the world, expected 1")
    return int(roots[0])


def _move_root(model: mujoco.MjModel, translation: FloatArray, up: FloatArray | None) -> None:
    model.body_pos[root_body(model)] = translation if up is None else np.asarray(up) @ translation


def rig_dofs(model: mujoco.MjModel) -> tuple[list[str], IntArray]:
    """(names, qpos addresses) of every rig DOF: ``joint_<i>_<axis>`` in joint order, axes x, y, z."""
    index = RigIndex.from_model(model)
    names = [dof_name(i, axis) for i in range(index.num_joints) for axis in AXES]
    return names, index.qpos.reshape(-1).copy()


def clip_from_poses(
    model: mujoco.MjModel,
    times: Sequence[float] | FloatArray,
    qpos: FloatArray,
    *,
    dofs: Sequence[str] | None = None,
    root: FloatArray | None = None,
    character: str | Path | None = None,
    fps: float | None = None,
    metadata: Sequence[str] = (),
    root_quats: FloatArray | None = None,
) -> Clip:
    """A clip of whole qpos rows (T, nq) at ``times``; ``dofs`` the columns to write (default every rig DOF);
    ``character`` the bundle's path as the user gave it (the header names it by
    :func:`~kinrig.io.paths.character_name`); ``root_quats`` (T, 4) a free root's orientation (w, x, y, z), kept
    as continuous Euler angles (:func:`root_euler_angles`). The clip holds ``qpos`` itself when it is float64
    already (no copy): change neither afterwards."""
    times = np.asarray(times, dtype=np.float64)
    qpos = np.asarray(qpos, dtype=np.float64)  # held, not copied (a long clip's poses are large)
    qpos = qpos.reshape(1, -1) if qpos.ndim < 2 else qpos
    if times.ndim != 1 or times.size == 0 or qpos.shape != (times.size, model.nq):
        raise KinrigError(f"a clip needs (T,) times and (T, {model.nq}) qpos, got {times.shape} and {qpos.shape}")
    if not (np.isfinite(times).all() and np.isfinite(qpos).all()):
        raise KinrigError("clip times and poses must be finite")
    if np.any(np.diff(times) <= 0):
        raise KinrigError("clip times must increase")
    if dofs is None:
        names, addresses = rig_dofs(model)
    else:
        index = _index_or_none(model)
        names = list(dofs)
        addresses = np.array([model.jnt_qposadr[dof_hinge(model, d, index)] for d in names], dtype=np.int64)
    if root is not None:
        root = np.array(root, dtype=np.float64).reshape(times.size, 3)
    euler = None if root_quats is None else root_euler_angles(np.reshape(root_quats, (times.size, 4)))
    return Clip(
        times,
        qpos,
        tuple(names),
        addresses,
        root,
        None if character is None else character_name(character),
        fps,
        _checked_metadata(metadata),
        euler,
    )


def root_euler_angles(quats: FloatArray) -> FloatArray:
    """(T, 3) Euler angles (radians, :data:`ROOT_ORDER`) of the orientations ``quats`` (T, 4), continuous over
    time: each angle unwrapped (no step of more than π between rows), and where the middle angle passes ±90°
    the other solution (α + π, π − β, γ + π) taken when it is the nearer to the previous row, so that linear
    interpolation between rows turns the short way."""
    angles = euler_angles(quat_to_matrix(np.asarray(quats, dtype=np.float64)), ROOT_ORDER)
    middle = AXES.index(ROOT_ORDER[1])
    for k in range(1, len(angles)):
        previous = angles[k - 1]
        other = angles[k] + np.pi
        other[middle] = np.pi - angles[k][middle]
        candidates = [angles[k], other]
        steps = [np.abs(_wrap(c - previous)).sum() for c in candidates]
        chosen = candidates[int(np.argmin(steps))]
        angles[k] = previous + _wrap(chosen - previous)
    return angles


def _wrap(angles: FloatArray) -> FloatArray:
    """Angles wrapped into [−π, π)."""
    return np.asarray((angles + np.pi) % (2 * np.pi) - np.pi)


class ClipRecorder:
    """Appends poses as they are shown (cheap: one row copy into a growing buffer), then makes a clip.

    Times are whatever clock the caller passes (the recording starts at the first one: times are shifted to 0).
    """

    def __init__(self, model: mujoco.MjModel, *, with_root: bool = False, capacity: int = 1024) -> None:
        self.model = model
        self._qpos = np.empty((capacity, model.nq))
        self._times = np.empty(capacity)
        self._root: FloatArray | None = np.empty((capacity, 3)) if with_root else None
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, t: float, qpos: FloatArray, root: FloatArray | None = None) -> bool:
        """Add the pose ``qpos`` at time ``t``; a time not after the last one is skipped (returns False)."""
        k = self._count
        if k and t <= self._times[k - 1]:
            return False
        if k == self._times.size:
            self._grow()
        self._times[k] = t
        self._qpos[k] = qpos
        if self._root is not None:
            self._root[k] = 0.0 if root is None else root
        self._count = k + 1
        return True

    def _grow(self) -> None:
        size = 2 * self._times.size
        self._times = np.resize(self._times, size)
        self._qpos = np.resize(self._qpos, (size, self.model.nq))
        if self._root is not None:
            self._root = np.resize(self._root, (size, 3))

    def clear(self) -> None:
        self._count = 0

    def clip(
        self, *, fps: float | None = None, character: str | Path | None = None, metadata: Sequence[str] = ()
    ) -> Clip:
        """The recorded poses as a clip (times from 0); with ``fps``, resampled to that rate."""
        if not self._count:
            raise KinrigError("nothing recorded")
        n = self._count
        root = None if self._root is None else self._root[:n].copy()
        clip = clip_from_poses(
            self.model,
            self._times[:n] - self._times[0],
            self._qpos[:n].copy(),
            root=root,
            character=character,
            metadata=metadata,
        )
        return clip.resample(fps) if fps is not None and n > 1 else clip


def read_clip(path: str | Path, model: mujoco.MjModel) -> Clip:
    """Read and check a clip file against ``model`` (module docstring); InputError ``file:line`` on a defect."""
    path = Path(path)
    lines = read_text(path, "clip").splitlines()  # a BOM and CRLF line ends read like any other text
    character, fps, metadata, header, rows = _split(path, lines)
    if header is None:
        raise InputError(path, "empty clip (expected a header line 't,joint_<i>_<axis>,...')")
    header_line, header_text = header
    names = [c.strip() for c in header_text.split(",")]
    if names[0] != "t":
        raise InputError(path, "the first column must be 't' (seconds)", header_line)
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise InputError(path, f"column {name!r} appears twice", header_line)
        seen.add(name)
    root_cols: list[int] = []
    euler_cols: list[int] = []
    for group, what in ((ROOT_COLUMNS, "root travel"), (ROOT_ROTATION_COLUMNS, "the root's orientation")):
        given = [c for c in group if c in seen]
        if given and len(given) != 3:
            raise InputError(path, f"{what} needs all of {', '.join(group)}", header_line)
        if given:
            (root_cols if group is ROOT_COLUMNS else euler_cols).extend(names.index(c) for c in group)
    dof_cols = [i for i, n in enumerate(names) if i > 0 and n not in (*ROOT_COLUMNS, *ROOT_ROTATION_COLUMNS)]
    dofs = [names[i] for i in dof_cols]
    index = _index_or_none(model)
    try:
        hinges = [dof_hinge(model, d, index) for d in dofs]
    except ValueError as err:
        raise InputError(path, f"header: {err}", header_line) from None
    addresses = model.jnt_qposadr[hinges].astype(np.int64)
    limited = model.jnt_limited[hinges].astype(bool)
    lower = np.where(limited, np.degrees(model.jnt_range[hinges, 0]) - LIMIT_SLACK_DEG, -np.inf)
    upper = np.where(limited, np.degrees(model.jnt_range[hinges, 1]) + LIMIT_SLACK_DEG, np.inf)
    if not rows:
        raise InputError(path, "no poses after the header", header_line)
    table = np.empty((len(rows), len(names)))
    for k, (number, line) in enumerate(rows):
        cells = line.split(",")
        if len(cells) != len(names):
            raise InputError(path, f"expected {len(names)} values, got {len(cells)}", number)
        try:
            table[k] = [float(c) for c in cells]
        except ValueError:
            bad = next(c for c in cells if not is_number(c))
            raise InputError(path, f"{bad.strip()!r} is not a number", number) from None
        values = table[k]
        if not np.isfinite(values).all():
            column = names[int(np.flatnonzero(~np.isfinite(values))[0])]
            raise InputError(path, f"{column} must be finite, got {values[names.index(column)]}", number)
        if k and values[0] <= table[k - 1, 0]:
            raise InputError(path, f"t = {values[0]:g} does not increase (previous {table[k - 1, 0]:g})", number)
        angles = values[dof_cols]
        outside = np.flatnonzero((angles < lower) | (angles > upper))
        if outside.size:
            d = int(outside[0])
            low, high = np.degrees(model.jnt_range[hinges[d]])
            raise InputError(
                path, f"{dofs[d]} = {angles[d]:g}° is outside the joint's limits [{low:g}, {high:g}]", number
            )
    qpos = np.tile(rest_qpos(model), (len(rows), 1))
    qpos[:, addresses] = np.radians(table[:, dof_cols])
    root = table[:, root_cols].copy() if root_cols else None
    euler = np.radians(table[:, euler_cols]) if euler_cols else None
    return Clip(table[:, 0].copy(), qpos, tuple(dofs), addresses, root, character, fps, tuple(metadata), euler)


def clip_character(path: str | Path) -> Path | None:
    """The bundle a clip file's ``character`` line names (``critter``: the bundled one), if it exists (None if
    the clip names none, cannot be read, or names a bundle that is not there)."""
    try:
        lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    except (OSError, ValueError):
        return None
    name = _split(Path(path), lines)[0]
    bundle = None if name is None else named_character(name)
    return bundle if bundle is not None and bundle.exists() else None


def _split(
    path: Path, lines: list[str]
) -> tuple[str | None, float | None, list[str], tuple[int, str] | None, list[tuple[int, str]]]:
    """(character, fps, metadata, (line, header), [(line, row)]) of a clip file's lines."""
    character: str | None = None
    fps: float | None = None
    metadata: list[str] = []
    header: tuple[int, str] | None = None
    rows: list[tuple[int, str]] = []
    for number, line in enumerate(lines, 1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if header is not None:
                continue  # comments between rows are just comments
            text = stripped[1:].strip()
            key, _, value = text.partition(":")
            if text == FORMAT_LINE:
                continue
            if key.strip() == "character" and value.strip():
                character = value.strip()
            elif key.strip() == "fps" and value.strip():
                try:
                    fps = float(value)
                except ValueError:
                    raise InputError(path, f"fps {value.strip()!r} is not a number", number) from None
                if not (math.isfinite(fps) and fps > 0):
                    raise InputError(path, f"fps must be > 0, got {value.strip()}", number)
            else:
                metadata.append(text)
        elif header is None:
            header = (number, stripped)
        else:
            rows.append((number, stripped))
    return character, fps, metadata, header, rows


def _interpolate(times: FloatArray, values: FloatArray, at: FloatArray) -> FloatArray:
    """Rows of ``values`` (T, …) linearly interpolated at times ``at`` (clamped to [times[0], times[-1]])."""
    if times.size == 1:
        return np.repeat(values[:1], at.size, axis=0)
    at = np.clip(at, times[0], times[-1])
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, times.size - 2)
    u = ((at - times[k]) / (times[k + 1] - times[k])).reshape(-1, *([1] * (values.ndim - 1)))
    return (1.0 - u) * values[k] + u * values[k + 1]


def _index_or_none(model: mujoco.MjModel) -> RigIndex | None:
    try:
        return RigIndex.from_model(model)
    except ValueError:
        return None  # not a kinrig model: hinge names only


def _checked_metadata(lines: Sequence[str]) -> tuple[str, ...]:
    out = []
    for line in lines:
        for part in str(line).splitlines() or [""]:
            key = part.partition(":")[0].strip()
            if key in _RESERVED or part.strip() == FORMAT_LINE:
                raise KinrigError(f"metadata line {part!r} would be read back as the clip's {key or 'format'}")
            out.append(part)
    return tuple(out)
