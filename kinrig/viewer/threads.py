"""The viewer's two helper threads: the pose worker (IK + skinning) and the overlay writer.

    display loop (main, :mod:`~kinrig.viewer.app`): newest pose → qpos and skin vertices (under the lock)
                          → sync → read the targets (under the lock) → worker.submit, keys, picking
    PoseWorker:           wait for new targets → IK (warm start, sub-steps) → skinning → publish a Frame
                          (or, following a puppet or a clip: poll its pose → skinning → publish)
    OverlayWriter:        the HUD text a few times a second (``viewer.set_texts`` waits for a drawn frame)

IK runs at the rate the targets change, on the worker's own ``MjData``; every pose it publishes is skinned, so
the display loop only copies vertices into ``model.skin_vert`` (no upload, no wait: :mod:`~kinrig.scene.stage`).
After submitting new targets the display loop waits (briefly, :meth:`PoseWorker.wait_published`) for their
pose, so that each sync hands the viewer the pose of the newest targets rather than the previous one.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.scene.playback import ClipPlayer
from kinrig.scene.session import Frame, Session
from kinrig.viewer.passive import OverlayText, PassiveViewer
from kinrig.viewer.rates import RateMeter

if TYPE_CHECKING:
    from kinrig.servo import Mirror, PuppetReader

#: An unconverged solve is continued (warm-started) this many times before the worker waits for new targets.
REFINE_ROUNDS = 2


class PoseWorker(threading.Thread):
    """Solves and skins on its own thread and data; :meth:`latest` gives the newest :class:`Frame`.

    Targets are (k, 7) rows: position (x, y, z), then orientation (w, x, y, z), used for the handles that have
    orientation on. Changes of the session (IK method, skinning, vertex handles, pins, reset) are requested
    with :meth:`request` and made here, between solves, so the solver is never rebuilt under a running solve."""

    #: How often the worker polls a puppet reader (``--from-puppet``) or a clip player (``--clip``) for a pose.
    PUPPET_PERIOD = 1.0 / 50.0

    def __init__(
        self,
        session: Session,
        mirror: Mirror | None = None,
        reader: PuppetReader | None = None,
        player: ClipPlayer | None = None,
    ) -> None:
        super().__init__(name="kinrig-pose", daemon=True)
        self.session = session
        self.mirror = mirror  # kinrig.servo.Mirror: gets every solved qpos
        self.reader = reader  # kinrig.servo.PuppetReader: replaces the targets as input
        self.player = player  # kinrig.scene.playback.ClipPlayer: replaces the targets as input
        self.follows = reader is not None or player is not None
        self.data = session.new_data()
        self.rate = RateMeter()
        self._cond = threading.Condition()
        self._targets: FloatArray | None = None
        self._rounds_left = 0
        self._actions: list[Callable[[], object]] = []
        self._stopping = False
        self._latest: Frame | None = None
        self._serial = 0
        self._busy = False  # a job taken and not yet published
        self.error: BaseException | None = None

    def submit(self, targets: FloatArray) -> None:
        with self._cond:
            if self._targets is None or not np.array_equal(targets, self._targets):
                self._targets = targets.copy()
                self._rounds_left = REFINE_ROUNDS
                self._cond.notify_all()

    def request(self, action: Callable[[], object], targets: FloatArray | None = None) -> None:
        """Run ``action`` on the worker before its next solve (then solve again, for ``targets`` if given)."""
        with self._cond:
            self._actions.append(action)
            if targets is not None:
                self._targets = targets.copy()
            self._rounds_left = max(self._rounds_left, 1)
            self._cond.notify_all()

    def reset(self, targets: FloatArray) -> None:
        """Back to the rest pose with ``targets`` (the rest targets) at once: IK warm-started anywhere else
        could reach them in another pose (the chains are redundant)."""

        def rest() -> None:
            self.data = self.session.new_data()

        self.request(rest, targets)

    def wait_published(self, serial: int, timeout: float) -> None:
        """Wait until a pose newer than ``serial`` is published or the worker has nothing left to do, at most
        ``timeout`` seconds: the display loop syncs the pose for the targets it just submitted, not a stale one."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._serial <= serial and not self._stopping and (self._busy or self._pending()):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return
                self._cond.wait(remaining)

    def _pending(self) -> bool:
        return not self.follows and self._targets is not None and self._rounds_left > 0

    def latest(self) -> tuple[int, Frame | None]:
        with self._cond:
            return self._serial, self._latest

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self.ident is not None:  # started
            self.join(timeout=5.0)

    def run(self) -> None:
        try:
            if self.follows:
                self._follow()
            else:
                self._loop()
        except BaseException as err:  # reported by the display loop, which then exits
            self.error = err

    def _publish(self, frame: Frame) -> None:
        self.rate.tick()
        with self._cond:
            self._latest, self._serial = frame, self._serial + 1
            self._busy = False
            self._cond.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._stopping and (self._targets is None or self._rounds_left <= 0):
                    self._cond.wait()
                if self._stopping or self._targets is None:
                    return
                targets = self._targets.copy()
                actions, self._actions = self._actions, []
                self._rounds_left -= 1
                self._busy = True
            for action in actions:
                action()
            if targets.shape != (self.session.solver.count, 7):
                with self._cond:  # submitted before a vertex handle came or went: the next submission fits
                    self._busy = False
                    self._cond.notify_all()
                continue
            frame = self.session.step(self.data, targets[:, :3], orientations=targets[:, 3:])
            if self.mirror is not None:
                self.mirror.submit(frame.qpos)
            self._publish(frame)
            with self._cond:
                if frame.converged and not self._actions:
                    self._rounds_left = 0

    def _follow(self) -> None:
        """Pose from the puppet reader or the clip player, no IK; publish each new pose, skinned."""
        last: FloatArray | None = None
        last_root: FloatArray | None = None
        while True:
            with self._cond:
                if self._stopping:
                    return
                actions, self._actions = self._actions, []
            for action in actions:
                action()
            root, t, frame = None, None, None
            # the clip moves the root body of the model the display loop shares: placed and read under one lock
            with self.player.model_lock if self.player is not None else contextlib.nullcontext():
                if self.player is None:
                    assert self.reader is not None  # following one or the other
                    self.reader.apply(self.data.qpos)
                else:
                    t = self.player.time()
                    root = self.player.apply(self.data, t)
                moved = root is not None and (last_root is None or not np.array_equal(root, last_root))
                if actions or moved or last is None or not np.array_equal(self.data.qpos, last):
                    last, last_root = self.data.qpos.copy(), root
                    frame = self.session.pose_frame(self.data)
            if frame is not None:
                frame.root = root
                frame.time = t
                if self.mirror is not None:
                    self.mirror.submit(frame.qpos)
                self._publish(frame)
            with self._cond:
                self._cond.wait(timeout=self.PUPPET_PERIOD)


class OverlayWriter(threading.Thread):
    """Writes ``overlay()`` (the HUD: :mod:`~kinrig.viewer.hud`) into the viewer a few times a second, when it
    changed."""

    PERIOD = 0.25

    def __init__(self, viewer: PassiveViewer, overlay: Callable[[], list[OverlayText]]) -> None:
        super().__init__(name="kinrig-overlay", daemon=True)
        self.viewer, self.overlay = viewer, overlay
        self.stopping = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            text = None
            while not self.stopping.wait(self.PERIOD) and self.viewer.is_running():
                overlay = self.overlay()
                if overlay != text:
                    self.viewer.set_texts(overlay)
                    text = overlay
        except BaseException as err:
            self.error = err

    def stop(self) -> None:
        self.stopping.set()
        if self.ident is not None:
            self.join(timeout=5.0)
