"""The handle of MuJoCo's passive viewer, typed: the members of it that kinrig uses.

``mujoco.viewer.launch_passive`` returns a ``mujoco.viewer.Handle``, for which MuJoCo ships no type information;
:class:`PassiveViewer` names the few members the viewer calls, so that mypy checks every call against them (and
any handle with those members will do). The contract (MuJoCo's): edit the model and the data under
:meth:`~PassiveViewer.lock`; :meth:`~PassiveViewer.sync` hands them to the viewer's own thread, which draws from
its copy, and is where a mouse drag lands on a mocap body (what kinrig relies on: docs/viewer.md).
"""

from __future__ import annotations

import threading
import time
from contextlib import AbstractContextManager
from typing import Any, Protocol

import mujoco

#: One text of the overlay: (font, corner, left column, right column), as ``set_texts`` takes it.
OverlayText = tuple["mujoco.mjtFontScale", "mujoco.mjtGridPos", str, str]


class PassiveViewer(Protocol):
    """What kinrig uses of ``mujoco.viewer.Handle``."""

    @property
    def cam(self) -> mujoco.MjvCamera:
        """The camera the window shows (the user turns, zooms and pans it)."""

    @property
    def opt(self) -> mujoco.MjvOption:
        """The window's visualisation options (geom and skin groups, flags)."""

    @property
    def perturb(self) -> mujoco.MjvPerturb:
        """The selection and drag of MuJoCo's gestures (double-click, Ctrl+drag)."""

    @property
    def viewport(self) -> mujoco.MjrRect | None:
        """The 3D view's rectangle in pixels (None before the window is up)."""

    @property
    def user_scn(self) -> mujoco.MjvScene:
        """Geoms added to every drawn frame, and render flags overriding the window's."""

    def lock(self) -> AbstractContextManager[object]:
        """Held while editing the model, the data or the members above (the viewer's thread draws under it)."""

    def sync(self) -> None:
        """Hand the model and data to the viewer's thread; apply a drag to the mocap bodies."""

    def is_running(self) -> bool:
        """False once the window is closed."""

    def close(self) -> None:
        """Close the window (the viewer's thread stops soon after)."""

    def set_texts(self, texts: list[OverlayText]) -> None:
        """Replace the overlay's texts (waits for a drawn frame)."""


class Window:
    """MuJoCo's passive viewer opened on ``model``/``data`` (``launch_passive``'s keyword arguments), with the
    threads it started: closing joins them, so the process never exits while the viewer's thread still draws
    (a heavy frame takes a second under llvmpipe, and exiting mid-frame crashes the process)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, **options: Any) -> None:
        import mujoco.viewer

        before = set(threading.enumerate())
        self.viewer: PassiveViewer = mujoco.viewer.launch_passive(model, data, **options)
        self.drawing = set(threading.enumerate()) - before  # the viewer's own (daemon) thread

    def close(self, timeout: float = 5.0) -> None:
        """Close the window, wait up to ``timeout`` seconds for its thread to finish its frame and stop, then
        half a second more for it to let go of GLX."""
        self.viewer.close()
        deadline = time.monotonic() + timeout
        while self.viewer.is_running() and time.monotonic() < deadline:
            time.sleep(0.05)
        for thread in self.drawing:
            thread.join(max(deadline - time.monotonic(), 0.0))
        time.sleep(0.5)
