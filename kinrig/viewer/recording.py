"""Clips in and out of the viewer: pictures and recordings of what it shows, and ``--clip`` playback.

Pictures (:class:`Snapshots`): F12's screenshot and End's JPEG frames are the view rendered offscreen with the
same camera, pose, mesh and style. Recordings (:class:`Recorder`; the clip format: :mod:`kinrig.io.clip`): End
records JPEG frames (:data:`RECORD_FPS`, at most :data:`RECORD_LIMIT`) into ``kinrig-recording-<time>/`` in the
output folder and, beside them, ``clip.csv`` (one pose per frame); Keypad 0 records the poses shown (each display
tick) and writes them, resampled to :data:`RECORD_FPS`, to ``kinrig-clip-<time>.csv``; ``--record OUT.csv``
records from start to exit into OUT.csv (with ``--from-puppet``: the puppet, posed by hand, as a motion-capture
device).

Playback (:class:`Playback`): ``--clip CLIP`` plays a clip (:mod:`~kinrig.scene.playback`) on the pose worker as
it follows a puppet: no IK, the targets sit on the handles, a clip's root travel moves the root body, and the
free camera's lookat follows it (:mod:`~kinrig.scene.camera`: ``--camera track``, the default when the clip moves
its root; ``fixed``): each pose shown moves the lookat by the change of the track's shift since the last, so the
user's turn, zoom and pan stay.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import KinrigError
from kinrig.io.clip import ClipRecorder, read_clip
from kinrig.render.offscreen import FrameRenderer, save_image
from kinrig.scene.camera import CameraTrack, clip_track
from kinrig.scene.character import Character
from kinrig.scene.display import SkeletonStyle, SkinDisplay, copy_camera
from kinrig.scene.playback import ClipPlayer
from kinrig.scene.session import Frame
from kinrig.viewer.passive import PassiveViewer

#: Frames per second of End's JPEG frames and of every clip the viewer writes.
RECORD_FPS = 15
#: End's recording stops after this many frames.
RECORD_LIMIT = 600


class Snapshots:
    """The view rendered offscreen. ``data`` and ``skin`` are the display's; ``kinematics(data)`` places a copy
    of the pose shown (its root too), ``decorate(scene, data)`` adds the geoms the window adds.

    The renderer (a GL context) is made on first use; :meth:`close` lets go of it."""

    def __init__(
        self,
        character: Character,
        style: SkeletonStyle,
        data: mujoco.MjData,
        skin: SkinDisplay,
        kinematics: Callable[[mujoco.MjData], None],
        decorate: Callable[[mujoco.MjvScene, mujoco.MjData], None],
    ) -> None:
        self.character, self.style, self.data, self.skin = character, style, data, skin
        self.kinematics, self.decorate = kinematics, decorate
        self.renderer: FrameRenderer | None = None

    def save(self, viewer: PassiveViewer, path: Path, *, skeleton: bool, wireframe: bool) -> bool:
        """Render what ``viewer`` shows and save it to ``path``; False (with a warning) if it cannot render."""
        try:
            if self.renderer is None:
                self.renderer = FrameRenderer(self.character, skeleton=skeleton, style=self.style)
            renderer = self.renderer
            option = renderer.offscreen.option
            SkeletonStyle.show_skeleton(option, skeleton)
            with viewer.lock():
                copy_camera(viewer.cam, renderer.camera)
                option.skingroup[:] = viewer.opt.skingroup
                data = mujoco.MjData(self.character.model)
                data.qpos[:], data.mocap_pos[:], data.mocap_quat[:] = (
                    self.data.qpos,
                    self.data.mocap_pos,
                    self.data.mocap_quat,
                )
                self.kinematics(data)
                renderer.offscreen.scene.flags[mujoco.mjtRndFlag.mjRND_WIREFRAME] = int(wireframe)
                positions = self.skin.world_vertices()
            pixels = renderer.frame(data, [positions], [""], lambda scene: self.decorate(scene, data))
            save_image(pixels, path)
            return True
        except KinrigError as err:
            print(f"kinrig: warning: no screenshot: {err}", file=sys.stderr)
            return False

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class Recorder:
    """End's JPEG frames with their clip, and the clip of the poses shown (Keypad 0, ``--record``).

    ``data`` is the display's; ``with_root``: the clips carry the root's translation (a played clip moves it)."""

    def __init__(
        self,
        character: Character,
        data: mujoco.MjData,
        snapshots: Snapshots,
        output_dir: Path,
        with_root: bool,
    ) -> None:
        self.character, self.data, self.snapshots = character, data, snapshots
        self.output_dir, self.with_root = output_dir, with_root
        self.frames_dir: Path | None = None  # End's recording, while on
        self.frames_taken = 0
        self.frames_clip: ClipRecorder | None = None  # the poses of End's frames
        self.last_frame = 0.0
        self.clip: ClipRecorder | None = None  # Keypad 0 / --record, while on
        self.clip_path: Path | None = None

    def _new_clip(self) -> ClipRecorder:
        return ClipRecorder(self.character.model, with_root=self.with_root)

    def toggle_frames(self) -> None:
        """Start recording JPEG frames into a new folder in the output folder, or stop (writing their clip)."""
        if self.frames_dir is None:
            self.frames_dir = self.output_dir / time.strftime("kinrig-recording-%Y%m%d-%H%M%S")
            self.frames_dir.mkdir(parents=True, exist_ok=True)
            self.frames_taken = 0
            self.frames_clip = self._new_clip()
            print(f"recording to {self.frames_dir}/ (End stops)", flush=True)
            return
        print(f"recorded {self.frames_taken} frames in {self.frames_dir}/", flush=True)
        if self.frames_clip is not None and len(self.frames_clip):
            clip = self.frames_clip.clip(character=self.character.source)
            path = self.frames_dir / "clip.csv"
            replace(clip, fps=float(RECORD_FPS)).write(path)
            print(f"clip of the frames: {path}", flush=True)
        self.frames_dir, self.frames_clip = None, None

    def frame_due(self) -> bool:
        """Recording frames, and the next one is due."""
        return self.frames_dir is not None and time.monotonic() - self.last_frame >= 1.0 / RECORD_FPS

    def record_frame(self, viewer: PassiveViewer, root: FloatArray | None, *, skeleton: bool, wireframe: bool) -> None:
        """The next JPEG frame and its pose (``root``: the root's translation of the pose shown); stops at
        :data:`RECORD_LIMIT` frames, or when the view cannot be rendered."""
        assert self.frames_dir is not None
        self.last_frame = time.monotonic()
        path = self.frames_dir / f"{self.frames_taken:03d}.jpg"
        if not self.snapshots.save(viewer, path, skeleton=skeleton, wireframe=wireframe):
            self.toggle_frames()
            return
        if self.frames_clip is not None:
            with viewer.lock():
                self.frames_clip.append(self.frames_taken / RECORD_FPS, self.data.qpos, root)
        self.frames_taken += 1
        if self.frames_taken >= RECORD_LIMIT:
            self.toggle_frames()

    def toggle_clip(self, path: Path | None = None) -> None:
        """Start recording a clip of the poses shown (into ``path``, default a new file in the output folder),
        or stop and write it (resampled to :data:`RECORD_FPS`)."""
        if self.clip is None:
            self.clip_path = path or self.output_dir / time.strftime("kinrig-clip-%Y%m%d-%H%M%S.csv")
            self.clip = self._new_clip()
            print(f"recording a clip to {self.clip_path} (Keypad 0 stops)", flush=True)
            return
        recorder, target = self.clip, self.clip_path
        self.clip = None
        assert target is not None
        if len(recorder) == 0:
            print("kinrig: warning: no poses recorded, no clip written", file=sys.stderr)
            return
        clip = recorder.clip(fps=RECORD_FPS, character=self.character.source, metadata=["made by: kinrig view"])
        clip.write(target)
        print(f"clip: {target} ({clip.num_frames} frames, {clip.duration:.2f} s)", flush=True)

    def add_pose(self, qpos: FloatArray, root: FloatArray | None) -> None:
        """The pose shown now, into the clip being recorded if one is (the caller holds the viewer's lock)."""
        if self.clip is not None:
            self.clip.append(time.monotonic(), qpos, root)

    def stop(self) -> None:
        """Finish what is being recorded (at exit)."""
        if self.frames_dir is not None:
            self.toggle_frames()
        if self.clip is not None:
            self.toggle_clip()


class Playback:
    """``--clip``: the clip player the pose worker follows, and the free camera following the clip's root travel
    (module docstring). ``up``: the character's upright turn; ``size``: its size; ``camera``: ``--camera``."""

    def __init__(self, path: Path, model: mujoco.MjModel, up: FloatArray, size: float, camera: str | None) -> None:
        self.player = ClipPlayer(read_clip(path, model), model, up)
        reference = self.player.rest_root if self.player.rest_root is not None else np.zeros(3)
        self.track: CameraTrack | None = clip_track(self.player.clip, up, reference, size, camera)
        self.camera_shift = np.zeros(3)  # the track's shift the camera's lookat has now

    def follow(self, camera: mujoco.MjvCamera, frame: Frame) -> None:
        """A free camera's lookat moved with the clip's root travel to ``frame``'s time (the caller holds the
        viewer's lock)."""
        if self.track is None or frame.time is None or camera.type != mujoco.mjtCamera.mjCAMERA_FREE:
            return
        shift = self.track.offset(frame.time)
        camera.lookat[:] += shift - self.camera_shift
        self.camera_shift = shift

    def key(self, action: str) -> None:
        """Pause / resume the clip (``play``), or step it a frame back or on (``previous``, ``next``)."""
        player = self.player
        if action == "play":
            print(f"clip {'playing' if player.toggle() else 'paused'} at frame {player.frame()}", flush=True)
        else:
            frame = player.step(-1 if action == "previous" else 1)
            print(f"clip frame {frame} (t = {player.clip.times[frame]:.3f} s)", flush=True)
