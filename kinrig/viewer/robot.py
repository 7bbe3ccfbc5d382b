"""``kinrig view ROBOT.xml``: a robot (:mod:`kinrig.scene.robot`: its own geoms and meshes) in MuJoCo's passive
viewer, in its posture or playing a clip of its joints on a loop.

No IK and no skin here: the display loop writes the clip's pose at the playing time (interpolated between
frames: :meth:`~kinrig.scene.robot.RobotScene.pose_at`) into the viewer's data, runs ``mj_kinematics`` and syncs.
The clock, pause and stepping are :class:`~kinrig.scene.playback.ClipPlayer`'s; with ``--camera track`` (or
by default when the clip moves the free root) the free camera's lookat follows the root's smoothed travel
(:mod:`~kinrig.scene.camera`), the user's own pan and zoom kept. Keys are the character viewer's where they mean
the same (:mod:`~kinrig.viewer.keys`): Pause, Keypad −/+ for the clip, Insert (or SIGUSR1) writes the state
file (the robot, qpos, clip frame, camera, frames shown); MuJoCo's own keys still work.

Exit: closing the window, Ctrl-C or SIGTERM; the viewer is closed as :mod:`~kinrig.viewer.app` closes it
(:class:`~kinrig.viewer.passive.Window`).
"""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from kinrig.io.clip import Clip
from kinrig.scene.camera import clip_track
from kinrig.scene.display import copy_camera
from kinrig.scene.playback import ClipPlayer
from kinrig.scene.robot import RobotScene
from kinrig.viewer.app import IDLE_PERIOD, require_display
from kinrig.viewer.keys import Inbox
from kinrig.viewer.passive import PassiveViewer, Window
from kinrig.viewer.state import write_state


class RobotViewer(Inbox):
    """The display loop of ``kinrig view ROBOT.xml`` (module docstring)."""

    def __init__(
        self,
        scene: RobotScene,
        clip: Clip | None = None,
        *,
        camera: str | None = None,
        state_file: Path | None = None,
        output_dir: Path | None = None,
        quit_after: float | None = None,
        show_ui: bool = False,
        handle_signals: bool = True,
    ) -> None:
        super().__init__()
        self.scene = scene
        self.model = scene.model
        self.data = scene.new_data()
        self.clip = clip
        # the player keeps the time only: the root is the free joint's qpos, which pose_at writes
        self.player = None if clip is None else ClipPlayer(replace(clip, root=None), self.model, np.eye(3))
        self.track = None if clip is None else clip_track(clip, np.eye(3), scene.root_position(), scene.size(), camera)
        self.camera_shift = np.zeros(3)
        self.state_file = state_file or (output_dir or Path.cwd()) / "kinrig-view-state.json"
        self.quit_after = quit_after
        self.show_ui = show_ui
        self.handle_signals = handle_signals
        self.frames_shown = 0

    def run(self) -> int:
        require_display()
        handlers: dict[str, Any] = {}
        if self.handle_signals:
            for name in ("SIGTERM", "SIGUSR1", "SIGINT"):
                if name == "SIGINT" and signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
                    continue
                if hasattr(signal, name):
                    handlers[name] = signal.signal(getattr(signal, name), self.on_signal)
        window = Window(
            self.model, self.data, key_callback=self.on_key, show_left_ui=self.show_ui, show_right_ui=self.show_ui
        )
        viewer = window.viewer
        started = time.monotonic()
        try:
            with viewer.lock():
                viewport = viewer.viewport
                aspect = viewport.width / viewport.height if viewport is not None and viewport.height > 0 else 4 / 3
                copy_camera(self.scene.camera(aspect), viewer.cam)
                viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # as kinrig's viewer: slow under llvmpipe
            print(self.banner(), flush=True)
            while viewer.is_running() and not self.stop_requested:
                self.tick(viewer)
                if self.quit_after is not None and time.monotonic() - started > self.quit_after:
                    break
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            window.close()
            for name, handler in handlers.items():
                signal.signal(getattr(signal, name), handler)
        if self.interrupted:
            print("kinrig: interrupted", file=sys.stderr)
            return 130
        return 0

    def banner(self) -> str:
        robot = self.scene.robot
        what = "its posture" if self.clip is None else f"{self.clip.num_frames} frames of a clip on a loop"
        return f"{robot.path}: {len(robot.joints)} joints, {self.model.nbody - 1} bodies; showing {what}" + (
            "; Pause pauses, Keypad -/+ steps" if self.clip is not None else ""
        )

    def tick(self, viewer: PassiveViewer) -> None:
        """One pass: the clip's pose now into the data (and the camera along), sync, then the keys."""
        if self.player is not None and self.clip is not None:
            t = self.player.time()
            qpos = self.scene.pose_at(self.clip, t)
            with viewer.lock():
                self.data.qpos[:] = qpos
                mujoco.mj_kinematics(self.model, self.data)
                if self.track is not None and viewer.cam.type == mujoco.mjtCamera.mjCAMERA_FREE:
                    shift = self.track.offset(t)
                    viewer.cam.lookat[:] += shift - self.camera_shift
                    self.camera_shift = shift
        viewer.sync()
        self.frames_shown += 1
        while not self.keys.empty():
            self.act(self.keys.get(), viewer)
        time.sleep(IDLE_PERIOD)

    def act(self, action: str, viewer: PassiveViewer) -> None:
        if action == "state":
            with viewer.lock():
                state = self.state(viewer)
            write_state(self.state_file, state)
        elif action in ("play", "previous", "next"):
            if self.player is None:
                print("kinrig: no clip is playing (kinrig view ROBOT.xml --clip CLIP)", flush=True)
            elif action == "play":
                print(f"clip {'playing' if self.player.toggle() else 'paused'}", flush=True)
            else:
                frame = self.player.step(-1 if action == "previous" else 1)
                print(f"clip frame {frame} (t = {self.player.clip.times[frame]:.3f} s)", flush=True)

    def state(self, viewer: PassiveViewer) -> dict[str, Any]:
        """What the viewer shows (the caller holds the lock)."""
        cam = viewer.cam
        viewport = viewer.viewport
        clip = None
        if self.player is not None:
            clip = {
                "frames": self.player.clip.num_frames,
                "frame": self.player.frame(),
                "time": self.player.time(),
                "playing": self.player.playing,
            }
        return {
            "robot": str(self.scene.source),
            "qpos": self.data.qpos.tolist(),
            "body_positions": self.data.xpos.tolist(),
            "clip": clip,
            "frames_shown": self.frames_shown,
            "camera": {
                "lookat": list(map(float, cam.lookat)),
                "distance": float(cam.distance),
                "azimuth": float(cam.azimuth),
                "elevation": float(cam.elevation),
                "fovy": float(self.model.vis.global_.fovy),
            },
            "viewport": None if viewport is None else [int(viewport.width), int(viewport.height)],
        }


def view_robot(scene: RobotScene, clip: Clip | None = None, **options: Any) -> int:
    """Run the robot viewer until its window closes; the exit status (0, or 130 on Ctrl-C)."""
    return RobotViewer(scene, clip, **options).run()
