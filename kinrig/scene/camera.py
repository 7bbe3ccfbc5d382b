"""A camera that follows a clip's root travel (``--camera track``): the renderer's and the viewer's.

MuJoCo's tracking camera keeps its distance, azimuth and elevation and moves its lookat with a body. Here the
lookat moves with the root's *horizontal* travel, smoothed, so that the body's periodic sway and bob (a walk's
sideways rock, its speed changing with every step) do not shake the picture. For a clip played on a model whose
root body rests at r₀ (world frame), the free camera's lookat at clip time t is

    lookat(t) = lookat₀ + H (s(t) − r₀),    s(t) = ∫ g(u) r(t − u) du,    g(u) = exp(−u²/2σ²) / (σ √(2π)),

r(t) the root's world position (``up · root``, the character turned upright as shown), H = diag(1, 1, 0) the
horizontal projection (world z is up), lookat₀ the fixed camera's lookat, σ = :data:`SMOOTHING`. Distance and
angles are the fixed camera's (or the user's, in the viewer). A sway of period P keeps the fraction
exp(−2 (πσ/P)²) of its amplitude: with σ = 0.5 s, 4 % of a 1.25 s stride's sideways rock, 0.7 % at 1 s; a
travel that changes over several seconds passes. The kernel is symmetric, so a constant velocity passes
without lag. Beyond the clip's ends the path is continued by the straight line fitted (least squares) to its
first / last :data:`FIT_SPAN` σ, so that a walk's camera neither lags behind at the end nor runs ahead at the
start; within about 2σ of an end part of the sway shows (the kernel sees it on one side only).

The path is resampled on a uniform grid of at most σ/:data:`GRID` (clips may have irregular times) and convolved
there; :meth:`CameraTrack.offset` interpolates linearly between grid points (clamped to the clip).

Default (``camera=None``): track when the clip moves its root, i.e. its horizontal root position leaves its
first frame's by more than :data:`MOVES` of the character's size; else (and with ``camera="fixed"``) fixed.
"""

from __future__ import annotations

import math

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.io.clip import Clip

CAMERAS = ("track", "fixed")
#: σ of the smoothing (seconds): about half a walk's stride.
SMOOTHING = 0.5
#: Grid points per σ.
GRID = 20
#: Each end is continued by the line fitted to this many σ of the path.
FIT_SPAN = 4.0
#: A clip "moves its root" when its horizontal root travel exceeds this fraction of the character's size.
MOVES = 0.05
_HORIZONTAL = np.array([1.0, 1.0, 0.0])


class CameraTrack:
    """The lookat shift H (s(t) − r₀) for a root path (module docstring).

    ``times`` (T,) increasing seconds; ``path`` (T, 3) the root's world positions; ``reference`` r₀ (3,)."""

    def __init__(
        self, times: FloatArray, path: FloatArray, reference: FloatArray, smoothing: float = SMOOTHING
    ) -> None:
        times = np.asarray(times, dtype=np.float64)
        path = np.asarray(path, dtype=np.float64).reshape(times.size, 3)
        if not (math.isfinite(smoothing) and smoothing > 0):
            raise KinrigError(f"camera smoothing must be > 0 seconds, got {smoothing}")
        duration = float(times[-1] - times[0])
        count = max(int(math.ceil(duration * GRID / smoothing)), 1) + 1
        step = duration / (count - 1) if duration > 0 else smoothing / GRID
        self.grid = times[0] + step * np.arange(count)
        sampled = np.column_stack([np.interp(self.grid, times, path[:, a]) for a in range(3)])
        pad = int(math.ceil(FIT_SPAN * smoothing / step))
        fit = min(pad, count)
        before = _line(self.grid[:fit], sampled[:fit], self.grid[0] - step * np.arange(pad, 0, -1))
        after = _line(self.grid[-fit:], sampled[-fit:], self.grid[-1] + step * np.arange(1, pad + 1))
        padded = np.vstack([before, sampled, after])
        u = step * np.arange(-pad, pad + 1)
        kernel = np.exp(-0.5 * (u / smoothing) ** 2)
        kernel /= kernel.sum()
        smoothed = np.column_stack([np.convolve(padded[:, a], kernel, mode="valid") for a in range(3)])
        self.shift = (smoothed - np.asarray(reference, dtype=np.float64)) * _HORIZONTAL  # (count, 3)

    def offset(self, t: float) -> FloatArray:
        """(3,) the lookat shift at clip time ``t`` (clamped to the clip)."""
        return np.array([np.interp(t, self.grid, self.shift[:, a]) for a in range(3)])


def _line(times: FloatArray, values: FloatArray, at: FloatArray) -> FloatArray:
    """``values`` (n, 3) at ``times`` fitted by a straight line (a constant for one point), evaluated ``at``."""
    if times.size < 2:
        return np.repeat(values[:1], at.size, axis=0)
    centred = times - times.mean()
    slope = centred @ (values - values.mean(axis=0)) / (centred @ centred)
    return values.mean(axis=0) + np.outer(at - times.mean(), slope)


def root_travel(path: FloatArray) -> float:
    """The largest horizontal distance of a root path (T, 3), world frame, from its first point."""
    path = np.asarray(path, dtype=np.float64)
    return float(np.linalg.norm((path - path[0]) * _HORIZONTAL, axis=1).max())


def clip_track(
    clip: Clip, up: FloatArray, reference: FloatArray, size: float, camera: str | None = None
) -> CameraTrack | None:
    """The track for playing ``clip`` (its root turned by ``up``; ``reference``: the root body's rest position,
    world frame; ``size``: the character's), or None for a fixed camera (module docstring: ``camera`` None
    chooses)."""
    if camera is not None and camera not in CAMERAS:
        raise KinrigError(f"camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
    if camera == "fixed" or clip.root is None:
        return None
    path = clip.root @ np.asarray(up, dtype=np.float64).T
    if camera is None and root_travel(path) <= MOVES * size:
        return None
    return CameraTrack(clip.times, path, reference)
