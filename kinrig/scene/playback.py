"""Clip playback in the viewer (``kinrig view --clip CLIP``): a clock over a :class:`~kinrig.io.clip.Clip`.

The pose worker (:mod:`~kinrig.viewer.threads`) polls :meth:`ClipPlayer.apply` as it polls a servo puppet: it
writes the clip's pose at the current time into the worker's data (interpolated between frames) and, for a
clip with root travel, moves the root body (``model.body_pos``, turned upright by ``up`` as the character is).
The display loop shares the model and puts the root body back where its own pose (a frame behind, perhaps) has
it before its kinematics; each holds :attr:`ClipPlayer.model_lock` from placing the root to its kinematics.
Playing, the time loops over the clip: t = t₀ + (elapsed mod duration). Paused, it stays; stepping pauses and
moves to the previous or next frame of the clip (looping at the ends).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.io.clip import Clip, root_body


class ClipPlayer:
    """Plays ``clip`` (read against ``model``) on a loop; thread-safe (keys on the display loop, poses on the
    worker)."""

    def __init__(
        self, clip: Clip, model: mujoco.MjModel, up: FloatArray, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.clip = clip
        self.model = model
        self.up = np.asarray(up, dtype=np.float64)
        self.root_body = root_body(model) if clip.root is not None else -1
        self.rest_root = model.body_pos[self.root_body].copy() if self.root_body >= 0 else None
        self._clock = clock
        self._lock = threading.Lock()
        #: Held while the root body is placed and kinematics read it: the worker and the display loop share the
        #: model, each placing the root of its own pose.
        self.model_lock = threading.Lock()
        self._playing = True
        self._t = float(clip.times[0])  # the time shown while paused
        self._started = clock()  # clock reading at clip time times[0] (while playing)

    @property
    def playing(self) -> bool:
        return self._playing

    def time(self) -> float:
        """The clip time shown now (seconds, the clip's own times)."""
        with self._lock:
            return self._time()

    def _time(self) -> float:
        if not self._playing:
            return self._t
        start, duration = float(self.clip.times[0]), self.clip.duration
        elapsed = self._clock() - self._started
        return start + (elapsed % duration if duration > 0 else 0.0)

    def frame(self) -> int:
        """The clip frame at or before the time shown."""
        with self._lock:
            return self._frame(self._time())

    def _frame(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.clip.times, t + 1e-9, side="right") - 1, 0, self.clip.num_frames - 1))

    def toggle(self) -> bool:
        """Pause or resume (from the time shown); True if now playing."""
        with self._lock:
            if self._playing:
                self._t = self._time()
            else:
                self._started = self._clock() - (self._t - float(self.clip.times[0]))
            self._playing = not self._playing
            return self._playing

    def step(self, frames: int) -> int:
        """Pause and move ``frames`` frames on (negative: back), looping; the frame now shown."""
        with self._lock:
            t = self._time()
            current = self._frame(t)
            between = float(self.clip.times[current]) < t - 1e-9  # going back from between frames: to the earlier
            k = (current + frames + (1 if between and frames < 0 else 0)) % self.clip.num_frames
            self._playing = False
            self._t = float(self.clip.times[k])
            return k

    def root(self) -> FloatArray | None:
        """The root translation (bundle frame) at the time shown, or None for a clip without root travel."""
        return self.clip.root_at(self.time())

    def apply(self, data: mujoco.MjData, t: float | None = None) -> FloatArray | None:
        """The pose at clip time ``t`` (default: the time shown) into ``data.qpos`` (and the root body moved);
        the root translation used (None without root travel). Run ``mj_kinematics`` afterwards."""
        t = self.time() if t is None else t
        data.qpos[:] = self.clip.at(t)
        root = self.clip.root_at(t)
        if root is not None:
            self.place_root(root)
        return root

    def kinematics(self, data: mujoco.MjData, root: FloatArray | None) -> None:
        """``mj_kinematics`` of ``data`` with the root body at translation ``root`` (None: rest), under
        :attr:`model_lock`."""
        with self.model_lock:
            self.place_root(root)
            mujoco.mj_kinematics(self.model, data)

    def place_root(self, root: FloatArray | None) -> None:
        """Move the root body to translation ``root`` (bundle frame; None: back to rest)."""
        if self.root_body < 0:
            return
        self.model.body_pos[self.root_body] = self.rest_root if root is None else self.up @ root
