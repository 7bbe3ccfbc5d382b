"""The artifact report of a retargeted clip: feet on the ground, joints within their ranges and speeds, smoothness.

Every number is one of :mod:`kinrig.retarget.metrics` (its docstring has the rules and equations), measured on
the clip's world poses (its root travel included; an ``--in-place`` clip is measured as it travelled), the
capture scaled and turned into the character's frame beside it. Lengths are leg lengths L, speeds L/s, angles
degrees. :meth:`Artifacts.metrics` is the same report as one flat ``{name: float}`` (names below; nan where a
number does not apply), stable for tables of many clips:

===========================  ============================================================================
``leg_length``               L, model units
``ground``                   g, model units along up (the feet's lowest point at rest, or ``--ground``)
``skate_ratio``              mean skate of the feet over their contact frames / the capture's own
``skate_mean``, ``_max``     the feet's horizontal speed in the contact frames, L/s (both feet)
``capture_skate_mean``       the same of the capture's feet
``float_leg``                the largest height of a foot's lowest point above g in its contact frames, L
``float_mean``               its mean over the contact frames of both feet, L
``penetration_leg``          the deepest a foot's lowest point goes below g in any frame, L
``limit_excess_deg``         the largest excess of a joint angle over its range
``max_joint_speed_deg_s``    the largest joint speed (the root's angles left out: they carry the facing)
``speed_excess_deg_s``       the largest excess over ``--max-speed`` / the puppet's servo speeds (nan: none)
``jitter_ratio``             the largest over the handles of J_retarget / J_capture
``self_penetration_leg``     the deepest contact between bodies not parent and child, L (nan: no collision geoms)
``self_penetration_frames``  the frames that have one (nan: no collision geoms)
``<name>.<foot>``            per foot: ``contact_frames``, ``skate_mean``, ``skate_max``, ``capture_skate_mean``,
                             ``float_mean``, ``float_max``, ``penetration``
``jitter.<handle>``          per handle: J_retarget / L, and ``capture_jitter.<handle>``
===========================  ============================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray, IntArray
from kinrig.core.errors import KinrigError
from kinrig.core.naming import RigIndex, dof_hinge
from kinrig.core.rig import Rig
from kinrig.core.rotations import AXES
from kinrig.retarget import metrics
from kinrig.retarget.collisions import clip_self_penetration, has_collision_geoms
from kinrig.retarget.feet import FeetPaths, Stance
from kinrig.retarget.solve import FOLLOW_FRAMES

NAN = float("nan")


@dataclass
class FootReport:
    """One foot's numbers (module docstring)."""

    label: str
    contact_frames: int
    skate_mean: float
    skate_max: float
    capture_skate_mean: float
    capture_skate_max: float
    float_mean: float
    float_max: float
    penetration: float
    penetration_frame: int


@dataclass
class Artifacts:
    """The report (module docstring)."""

    leg: float
    ground: float
    feet: list[FootReport]
    skate_ratio: float
    skate_mean: float
    skate_max: float
    capture_skate_mean: float
    float_mean: float
    limit_excess_deg: float
    limit_where: str
    max_speed_deg_s: float
    max_speed_where: str
    speed_excess_deg_s: float
    speed_excess_where: str
    labels: list[str]
    jitter: FloatArray
    capture_jitter: FloatArray
    self_penetration: float
    self_penetration_frames: float
    contacts: np.ndarray  # (f, T) the capture's contact frames of each foot

    @property
    def float_leg(self) -> float:
        return max((f.float_max for f in self.feet if not math.isnan(f.float_max)), default=NAN)

    @property
    def penetration_leg(self) -> float:
        return max((f.penetration for f in self.feet), default=NAN)

    @property
    def jitter_ratio(self) -> float:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = self.jitter / self.capture_jitter
        finite = ratios[np.isfinite(ratios)]
        return float(finite.max()) if finite.size else NAN

    def metrics(self) -> dict[str, float]:
        """The report as one flat dict (module docstring)."""
        out = {
            "leg_length": self.leg,
            "ground": self.ground,
            "skate_ratio": self.skate_ratio,
            "skate_mean": self.skate_mean,
            "skate_max": self.skate_max,
            "capture_skate_mean": self.capture_skate_mean,
            "float_leg": self.float_leg,
            "float_mean": self.float_mean,
            "penetration_leg": self.penetration_leg,
            "limit_excess_deg": self.limit_excess_deg,
            "max_joint_speed_deg_s": self.max_speed_deg_s,
            "speed_excess_deg_s": self.speed_excess_deg_s,
            "jitter_ratio": self.jitter_ratio,
            "self_penetration_leg": self.self_penetration,
            "self_penetration_frames": self.self_penetration_frames,
        }
        for foot in self.feet:
            for key in ("contact_frames", "skate_mean", "skate_max", "capture_skate_mean", "float_mean", "float_max"):
                out[f"{key}.{foot.label}"] = float(getattr(foot, key))
            out[f"penetration.{foot.label}"] = foot.penetration
        for label, mine, theirs in zip(self.labels, self.jitter.tolist(), self.capture_jitter.tolist(), strict=True):
            out[f"jitter.{label}"] = mine
            out[f"capture_jitter.{label}"] = theirs
        return out

    def lines(self) -> list[str]:
        """The report as ``key: value`` lines (printed, and written into the clip's header)."""
        pct = 100.0
        out = [
            f"leg length L: {self.leg:.6g} (ground at {self.ground:.6g})",
            f"skate: {self.skate_ratio:.2f}x the capture's ({self.skate_mean:.4f} L/s mean, "
            f"{self.skate_max:.3f} max, capture {self.capture_skate_mean:.4f}); floating max "
            f"{pct * self.float_leg:.2f} % L (mean {pct * self.float_mean:.3f}); penetration "
            f"{pct * self.penetration_leg:.2f} % L",
        ]
        for f in self.feet:
            out.append(
                f"foot {f.label}: {f.contact_frames} contact frames, skate mean {f.skate_mean:.4f} max "
                f"{f.skate_max:.3f} L/s (capture {f.capture_skate_mean:.4f} / {f.capture_skate_max:.3f}), floating "
                f"mean {pct * f.float_mean:.3f} max {pct * f.float_max:.2f} % L, penetration "
                f"{pct * f.penetration:.2f} % L (frame {f.penetration_frame})"
            )
        speed = f"largest joint speed {self.max_speed_deg_s:.0f} deg/s ({self.max_speed_where})"
        if not math.isnan(self.speed_excess_deg_s):
            speed += f", {self.speed_excess_deg_s:.0f} deg/s over its limit ({self.speed_excess_where})"
        out.append(f"limits: {self.limit_excess_deg:.3g} deg over a range ({self.limit_where}); {speed}")
        out.append(
            f"jitter: {self.jitter_ratio:.2f}x the capture's (worst handle); "
            + ", ".join(
                f"{label} {mine / theirs:.2f}x" if theirs > 0 else f"{label} -"
                for label, mine, theirs in zip(self.labels, self.jitter, self.capture_jitter, strict=True)
            )
        )
        if not math.isnan(self.self_penetration):
            out.append(
                f"self-penetration: {pct * self.self_penetration:.2f} % L deepest, in "
                f"{self.self_penetration_frames:.0f} frames"
            )
        return out


def speed_limits(model: mujoco.MjModel, max_speed: float | dict[str, float] | None) -> FloatArray | None:
    """(nq,) deg/s per qpos address (inf: no limit) from one limit for every hinge or a limit by DOF name
    (:func:`kinrig.core.naming.dof_hinge`: ``joint_<i>_<axis>`` or a hinge's own name); None for None."""
    if max_speed is None:
        return None
    limits = np.full(model.nq, np.inf)
    if isinstance(max_speed, dict):
        try:
            index: RigIndex | None = RigIndex.from_model(model)
        except ValueError:  # a robot's model: its hinges by their own names only
            index = None
        for dof, speed in max_speed.items():
            try:
                hinge = dof_hinge(model, dof, index)
            except ValueError as err:
                raise KinrigError(f"speed limit of {dof!r}: {err}") from None
            limits[model.jnt_qposadr[hinge]] = min(limits[model.jnt_qposadr[hinge]], speed)
    else:
        hinges = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
        limits[model.jnt_qposadr[hinges]] = float(max_speed)
    return limits


def rig_ranges(rig: Rig, qpos_address: IntArray, nq: int) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) (nq,) degrees: the rig's joint ranges at their qpos addresses (n, 3), ±inf elsewhere."""
    lower, upper = np.full(nq, -np.inf), np.full(nq, np.inf)
    for joint, axes in rig.limits.items():
        for axis, limit in axes.items():
            lower[qpos_address[joint, AXES.index(axis)]] = limit.lower
            upper[qpos_address[joint, AXES.index(axis)]] = limit.upper
    return lower, upper


def model_ranges(model: mujoco.MjModel) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) (nq,) degrees: the ranges of ``model``'s limited hinges at their qpos addresses, ±inf
    elsewhere (a robot's own joint ranges, as its file has them)."""
    lower, upper = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
    hinges = np.flatnonzero((model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) & (model.jnt_limited != 0))
    lower[model.jnt_qposadr[hinges]] = np.degrees(model.jnt_range[hinges, 0])
    upper[model.jnt_qposadr[hinges]] = np.degrees(model.jnt_range[hinges, 1])
    return lower, upper


def measure(
    model: mujoco.MjModel,
    qpos: FloatArray,
    paths: FeetPaths,
    stance: Stance,
    labels: list[str],
    fps: float,
    dof_names: list[str],
    ranges: tuple[FloatArray, FloatArray],
    speed_limits: FloatArray | None = None,
    skip: list[int] | None = None,
) -> Artifacts:
    """The report of poses ``qpos`` (T, nq) whose feet and handles move along ``paths``
    (:func:`kinrig.retarget.contacts.settled_paths`), with the feet, the capture and its contacts of ``stance``;
    ``ranges`` (lower, upper) (nq,) degrees per qpos address, the rig's own joint ranges (±inf: none; not the IK
    model's, which holds the root near rest); ``speed_limits`` (nq,) deg/s per qpos address (inf: none);
    ``skip`` qpos addresses left out of the speeds (the root's angles)."""
    feet, planted, up = stance.feet, stance.planted, stance.up
    ground, leg = stance.ground, stance.leg
    reports = []
    speeds_ret, speeds_cap, heights_ret, contacts = [], [], [], []
    for f, (foot, mask) in enumerate(zip(feet, planted, strict=True)):
        speed = metrics.horizontal_speed(paths.feet[f], up, fps)
        theirs = stance.capture_speed[f]
        lowest = paths.lowest[f]
        depth, frame = metrics.penetration(lowest, ground, leg)
        reports.append(
            FootReport(
                foot.label,
                int(mask.sum()),
                *metrics.skate(speed, mask, leg),
                *metrics.skate(theirs, mask, leg),
                *metrics.floating(lowest, mask, ground, leg),
                depth,
                frame,
            )
        )
        speeds_ret.append(speed[mask])
        speeds_cap.append(theirs[mask])
        heights_ret.append(lowest[mask])
        contacts.append(mask)
    if any(len(s) for s in speeds_ret):
        every = np.ones(sum(len(s) for s in speeds_ret), dtype=bool)
        mean, largest = metrics.skate(np.concatenate(speeds_ret), every, leg)
        capture_mean, _ = metrics.skate(np.concatenate(speeds_cap), every, leg)
        float_mean, _ = metrics.floating(np.concatenate(heights_ret), every, ground, leg)
        ratio = mean / capture_mean if capture_mean > 0 else NAN
    else:
        mean = largest = capture_mean = float_mean = ratio = NAN
    hinges = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    address = model.jnt_qposadr[hinges]
    lower, upper = ranges[0][address], ranges[1][address]
    moving = np.array([a not in set(skip or []) for a in address.tolist()])
    moved = address[moving]
    limits = None if speed_limits is None else speed_limits[moved]
    # the largest (first of equals) over frames in pieces of FOLLOW_FRAMES: (value, frame, dof) of each figure
    excess, frame, dof = -np.inf, 0, 0
    top: tuple[float, int, int] = (-np.inf, 0, 0)
    over: tuple[float, int, int] = (-np.inf, 0, 0)
    frames = len(qpos)
    for start in range(0, frames, FOLLOW_FRAMES):
        angles = np.degrees(qpos[max(start - 1, 0) : start + FOLLOW_FRAMES, address])  # from the previous frame
        first = 1 if start else 0  # the frames of this piece in ``angles``
        found, at, where = metrics.limit_excess(angles[first:], lower, upper)
        if found > excess:
            excess, frame, dof = found, start + at, where
        speeds = metrics.joint_speeds(angles[:, moving], fps)  # row r: the pair ending at frame start − first + r + 1
        if speeds.size:
            row, column = np.unravel_index(int(np.argmax(speeds)), speeds.shape)
            if speeds[row, column] > top[0]:
                top = (float(speeds[row, column]), start - first + int(row) + 1, int(column))
            if limits is not None:
                found, at, where = metrics.speed_excess(speeds, limits)
                if found > over[0]:
                    over = (found, start - first + at, where)
    limit_where = f"{dof_names[address[dof]]}, frame {frame}" if excess > 0 else "none"
    if top[0] > -np.inf:
        max_speed, speed_where = top[0], f"{dof_names[moved[top[2]]]}, frame {top[1]}"
    else:
        max_speed, speed_where = 0.0, "none"
    speed_excess, excess_where = NAN, ""
    if limits is not None:
        if over[0] == -np.inf:  # no speeds (one frame, or no moving DOF)
            over = metrics.speed_excess(np.zeros((0, len(moved))), limits)
        speed_excess = over[0]
        excess_where = f"{dof_names[moved[over[2]]]}, frame {over[1]}" if over[0] > 0 else "none"
    jitter = metrics.jitter(paths.handles, leg)
    capture_jitter = stance.capture_jitter
    depth_self, frames_self = NAN, NAN
    if has_collision_geoms(model):
        worst, _, count = clip_self_penetration(model, qpos)
        depth_self = 0.0 if worst is None else worst.depth / leg
        frames_self = float(count)
    return Artifacts(
        leg,
        ground,
        reports,
        ratio,
        mean,
        largest,
        capture_mean,
        float_mean,
        excess,
        limit_where,
        max_speed,
        speed_where,
        speed_excess,
        excess_where,
        labels,
        jitter,
        capture_jitter,
        depth_self,
        frames_self,
        planted,
    )
