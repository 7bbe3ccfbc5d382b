"""Offscreen rendering: a scripted animation solved frame by frame and written as JPEG frames.

The course's animation format: 800x600 JPEG frames ``000.jpg``, ``001.jpg``, … at 15 frames a second, at
most 600 of them; optionally an MP4 made from them by ffmpeg (when ``ffmpeg`` is on PATH). With
``side_by_side`` each frame is 1600x600: LBS on the left, DQS on the right, from one IK solution.

OpenGL without a display: EGL (Mesa's llvmpipe works on the CPU), else OSMesa. ``MUJOCO_GL=egl|osmesa``
chooses; otherwise EGL is tried in a child process first, because PyOpenGL binds its platform at first import
and could not switch to OSMesa in this process after a failed EGL attempt.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinrig.core.arrays import FloatArray, IntArray, RealArray
from kinrig.core.errors import KinrigError
from kinrig.io.clip import Clip, root_body
from kinrig.io.progress import progress
from kinrig.scene.camera import clip_track
from kinrig.scene.character import Character
from kinrig.scene.display import SkeletonStyle, SkinDisplay, default_camera
from kinrig.scene.robot import RobotScene
from kinrig.scene.script import FPS, MAX_FRAMES, Script
from kinrig.scene.session import Frame, Session
from kinrig.scene.stage import show_vertex_targets

WIDTH, HEIGHT = 800, 600
FRAME_NAME = "{:03d}.jpg"
JPEG_QUALITY = 92
_PROBE = "from mujoco.egl import GLContext; c = GLContext(8, 8); c.make_current(); c.free()"


def choose_backend() -> str:
    """``egl`` or ``osmesa`` (module docstring)."""
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    if wanted in ("egl", "osmesa"):
        return wanted
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform in ("egl", "osmesa"):
        return platform
    env = dict(os.environ, PYOPENGL_PLATFORM="egl", MUJOCO_GL="egl")
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
        if probe.returncode == 0:
            return "egl"
    except (OSError, subprocess.TimeoutExpired):
        pass
    return "osmesa"


def _gl_context(backend: str, width: int, height: int) -> Any:
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        return GLContext(width, height)
    except Exception as err:  # ImportError, OSError, GLError: each means "this backend is not usable here"
        raise KinrigError(
            f"offscreen OpenGL ({backend}) is not available: {err}. Install Mesa (Debian: libegl1 libegl-mesa0 "
            "libgl1-mesa-dri libopengl0, or libosmesa6) or set MUJOCO_GL=egl|osmesa"
        ) from None


class Offscreen:
    """An offscreen GL context with MuJoCo's renderer, scene and a fixed camera, for one model."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, backend: str | None = None) -> None:
        limit = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if width > limit[0] or height > limit[1]:
            raise ValueError(f"{width}x{height} exceeds the model's offscreen buffer {limit[0]}x{limit[1]}")
        self.model = model
        self.width, self.height = width, height
        self.backend = backend or choose_backend()
        self.gl = _gl_context(self.backend, width, height)
        self.gl.make_current()
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.scene = mujoco.MjvScene(model, maxgeom=2000)
        # no shadow pass: it halves the frame rate under llvmpipe and the frames look the same (one light
        # from above, plus the headlight)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self.option = mujoco.MjvOption()
        SkeletonStyle.show_skeleton(self.option, False)
        self.pixels = np.empty((height, width, 3), dtype=np.uint8)

    def draw(
        self,
        data: mujoco.MjData,
        camera: mujoco.MjvCamera,
        viewport: mujoco.MjrRect,
        label: str = "",
        extra: Callable[[mujoco.MjvScene], None] | None = None,
    ) -> None:
        """Render ``data``'s pose; ``extra`` may add geoms to the scene before it is drawn."""
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self.option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        if extra is not None:
            extra(self.scene)
        mujoco.mjr_render(viewport, self.scene, self.context)
        if label:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_BIG, mujoco.mjtGridPos.mjGRID_TOPLEFT, viewport, label, "", self.context
            )

    def read(self) -> NDArray[np.uint8]:
        """The frame as (height, width, 3) RGB, top row first."""
        mujoco.mjr_readPixels(self.pixels, None, mujoco.MjrRect(0, 0, self.width, self.height), self.context)
        return np.flipud(self.pixels).copy()

    def close(self) -> None:
        self.gl.make_current()
        self.context.free()
        self.gl.free()


@dataclass
class RenderSummary:
    frames: int
    directory: Path
    seconds: float
    backend: str
    size: tuple[int, int]
    max_error: float  # largest handle error over all frames
    mp4: Path | None


def save_image(pixels: NDArray[np.uint8], path: Path) -> None:
    """Write RGB pixels as JPEG (``.jpg``) or PNG (anything else), atomically."""
    try:
        from PIL import Image
    except ImportError:
        raise KinrigError("writing images needs Pillow: pip install pillow") from None
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() in (".jpg", ".jpeg"):
        Image.fromarray(pixels).save(tmp, format="JPEG", quality=JPEG_QUALITY)
    else:
        Image.fromarray(pixels).save(tmp, format="PNG")
    os.replace(tmp, path)


def encode_mp4(directory: Path, fps: int, output: Path) -> None:
    """Encode ``directory/000.jpg…`` with ffmpeg (H.264, yuv420p so that players accept it)."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise KinrigError("--mp4 needs ffmpeg on PATH (Debian: apt-get install ffmpeg); the JPEG frames are written")
    command = [
        ffmpeg,
        "-y",
        "-loglevel",
        "error",
        "-framerate",
        str(fps),
        "-i",
        str(directory / "%03d.jpg"),
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        str(output),
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise KinrigError(f"ffmpeg failed: {result.stderr.strip().splitlines()[-1] if result.stderr else '?'}")


class FrameRenderer:
    """Shows poses of one character offscreen: skinned vertices written into the display skin, then drawn
    (MuJoCo streams skin vertices with every frame: no mesh upload; :mod:`~kinrig.scene.stage`)."""

    def __init__(
        self,
        character: Character,
        side_by_side: bool = False,
        skeleton: bool = False,
        backend: str | None = None,
        style: SkeletonStyle | None = None,
    ) -> None:
        """``style``: the caller's (the viewer's), whose colours are kept; else a new one."""
        self.character = character
        self.side_by_side = side_by_side
        self.skin = SkinDisplay(character.model)
        width = 2 * WIDTH if side_by_side else WIDTH
        self.offscreen = Offscreen(character.model, width, HEIGHT, backend)
        if style is None:
            style = SkeletonStyle(character.model, character.index, character.rig.parents)
            style.set_skin(self.offscreen.option, visible=True, translucent=skeleton)
        self.style = style
        SkeletonStyle.show_skeleton(self.offscreen.option, skeleton)
        self.camera = default_camera(character.model, character.vertices, WIDTH / HEIGHT)

    def frame(
        self,
        data: mujoco.MjData,
        meshes: Sequence[RealArray],
        labels: Sequence[str],
        extra: Callable[[mujoco.MjvScene], None] | None = None,
    ) -> NDArray[np.uint8]:
        """Render ``meshes`` (one per viewport: (V, 3) vertex positions, world frame) in the pose of ``data``;
        ``extra`` may add geoms to each viewport's scene."""
        for k, positions in enumerate(meshes):
            self.skin.write(positions)
            viewport = mujoco.MjrRect(k * WIDTH, 0, WIDTH, HEIGHT)
            self.offscreen.draw(data, self.camera, viewport, labels[k], extra)
        return self.offscreen.read()

    def close(self) -> None:
        self.offscreen.close()


def render_animation(
    character: Character,
    script: Script,
    directory: str | Path,
    *,
    skinning: str = "lbs",
    ik_method: str = "dls",
    side_by_side: bool = False,
    skeleton: bool = False,
    mp4: str | Path | None = None,
    show_progress: bool = True,
    backend: str | None = None,
    on_frame: Callable[[Frame], None] | None = None,
) -> RenderSummary:
    """Solve and render every frame of ``script`` into ``directory`` (module docstring).

    ``on_frame`` sees every solved frame before it is drawn (``kinrig demo`` mirrors it to the puppet)."""
    frames = script.num_frames
    if not 0 < frames <= MAX_FRAMES:
        raise KinrigError(f"the script has {frames} frames; the course's format allows 1..{MAX_FRAMES}")
    if mp4 is not None and shutil.which("ffmpeg") is None:
        raise KinrigError("--mp4 needs ffmpeg on PATH (Debian: apt-get install ffmpeg)")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    session = Session(character, ik_method=ik_method, skinning=skinning)
    data = session.new_data()
    rest = session.rest_targets()
    size = character.size()
    show_vertex_targets(character.model, [v is not None for v in session.slots])
    renderer = FrameRenderer(character, side_by_side, skeleton, backend)
    start = time.perf_counter()
    worst = 0.0
    try:
        for number in progress(range(frames), frames, f"rendering {directory}", enabled=show_progress):
            targets = script.targets(number, rest, size)
            data.mocap_pos[session.target_mocap] = targets
            result = session.step(data, targets, skinning="lbs" if side_by_side else skinning)
            worst = max(worst, float(result.errors.max(initial=0.0)))
            if on_frame is not None:
                on_frame(result)
            assert result.positions is not None
            meshes = [result.positions]
            labels = [""]
            if side_by_side:
                meshes.append(session.skin(data, "dqs"))
                labels = ["LBS", "DQS"]
            save_image(renderer.frame(data, meshes, labels), directory / FRAME_NAME.format(number))
    finally:
        renderer.close()
    remove_stale_frames(directory, frames)
    elapsed = time.perf_counter() - start
    movie = Path(mp4) if mp4 is not None else None
    if movie is not None:
        encode_mp4(directory, script.fps, movie)
    width = 2 * WIDTH if side_by_side else WIDTH
    return RenderSummary(frames, directory, elapsed, renderer.offscreen.backend, (width, HEIGHT), worst, movie)


class StickFigure:
    """Bones (capsules) and joints (spheres) of a skeleton given by positions over time, drawn beside a
    character: turned upright like it and moved along ``side`` (a unit vector, world frame; default +x, a
    character's right) by 1.2 times the width of ``points`` across it, w = Σ_i |e_i side_i| (e: the extent of
    ``points``, the character at rest: a mesh's vertices, a robot's box corners)."""

    RGBA = np.array([0.15, 0.45, 0.9, 1.0], dtype=np.float32)

    def __init__(
        self,
        beside: tuple[Callable[[float], FloatArray], IntArray],
        points: FloatArray,
        clip: Clip,
        up: FloatArray,
        side: FloatArray | None = None,
    ) -> None:
        self.at, self.parents = beside
        self.up = up
        extent = points.max(axis=0) - points.min(axis=0)
        direction = np.array([1.0, 0.0, 0.0]) if side is None else np.asarray(side, dtype=np.float64)
        self.shift = 1.2 * float(np.abs(extent) @ np.abs(direction)) * direction
        self.radius = 0.012 * float(np.linalg.norm(extent))
        self.times = clip.times
        self.vertices = points

    def points(self, t: float) -> FloatArray:
        return np.asarray(self.at(t) @ self.up.T + self.shift)

    def fit_points(self, shifts: FloatArray) -> FloatArray:
        """The character's rest mesh and the figure in every frame less that frame's camera shift (T, 3): what
        the camera must see."""
        moved = (self.points(float(t)) - shift for t, shift in zip(self.times, shifts, strict=True))
        return np.vstack([self.vertices, *moved])

    def drawer(self, t: float) -> Callable[[mujoco.MjvScene], None]:
        points = self.points(t)

        def draw(scene: mujoco.MjvScene) -> None:
            for j, parent in enumerate(self.parents):
                if scene.ngeom + 2 > scene.maxgeom:
                    return
                geom = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(
                    geom,
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.full(3, 1.4 * self.radius),
                    points[j],
                    np.eye(3).ravel(),
                    self.RGBA,
                )
                scene.ngeom += 1
                if parent >= 0 and np.linalg.norm(points[j] - points[parent]) > 1e-9:
                    geom = scene.geoms[scene.ngeom]
                    mujoco.mjv_initGeom(
                        geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), self.RGBA
                    )
                    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, self.radius, points[parent], points[j])
                    scene.ngeom += 1

        return draw


def remove_stale_frames(directory: Path, frames: int) -> None:
    """Delete ``NNN.jpg`` from ``frames`` on: the frames of a longer earlier render."""
    for stale in sorted(directory.glob("[0-9][0-9][0-9].jpg")):
        if int(stale.stem) >= frames:
            stale.unlink()


def _course_frames(clip: Clip, mp4: str | Path | None) -> Clip:
    """``clip`` at the course's frame rate, checked against its frame limit (and ffmpeg there for ``mp4``)."""
    frames_clip = clip.resample(FPS)
    frames = frames_clip.num_frames
    if frames > MAX_FRAMES:
        raise KinrigError(
            f"the clip has {frames} frames at {FPS} fps ({clip.duration:.1f} s); the course's format allows "
            f"{MAX_FRAMES} ({MAX_FRAMES / FPS:.0f} s)"
        )
    if mp4 is not None and shutil.which("ffmpeg") is None:
        raise KinrigError("--mp4 needs ffmpeg on PATH (Debian: apt-get install ffmpeg)")
    return frames_clip


def render_clip(
    character: Character,
    clip: Clip,
    directory: str | Path,
    *,
    skinning: str = "lbs",
    side_by_side: bool = False,
    skeleton: bool = False,
    mp4: str | Path | None = None,
    show_progress: bool = True,
    backend: str | None = None,
    beside: tuple[Callable[[float], FloatArray], IntArray] | None = None,
    camera: str | None = None,
) -> RenderSummary:
    """Render ``clip`` (read against ``character.model``) resampled to 15 fps into ``directory``, as
    :func:`render_animation` renders a script: no IK, the targets sit on the handles, the root travels.

    ``beside`` = (positions at clip time t → (J, 3) in the bundle's frame, parents (J,)): a stick figure (the
    capture a clip was retargeted from) drawn to the character's right, same frame, same camera.
    ``camera``: ``"track"`` follows the root's travel, ``"fixed"`` does not, None chooses
    (:mod:`~kinrig.scene.camera`)."""
    frames_clip = _course_frames(clip, mp4)
    frames = frames_clip.num_frames
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model = character.model
    session = Session(character, skinning=skinning)
    data = session.new_data()
    up = character.turn
    root = model.body_pos.copy()  # apply() moves the root body; put it back afterwards
    track = clip_track(clip, up, root[root_body(model)], character.size(), camera)
    shifts = np.zeros((frames, 3))
    if track is not None:
        shifts = np.array([track.offset(float(t)) for t in frames_clip.times])
    renderer = FrameRenderer(character, side_by_side, skeleton, backend)
    figure = None if beside is None else StickFigure(beside, character.vertices, frames_clip, up)
    if figure is not None:
        renderer.camera = default_camera(model, figure.fit_points(shifts), WIDTH / HEIGHT)
    lookat = renderer.camera.lookat.copy()
    start = time.perf_counter()
    try:
        for number in progress(range(frames), frames, f"rendering {directory}", enabled=show_progress):
            renderer.camera.lookat[:] = lookat + shifts[number]
            extra = None if figure is None else figure.drawer(float(frames_clip.times[number]))
            frames_clip.apply(data, number, model, up=up)
            frame = session.pose_frame(data, skin=False)
            data.mocap_pos[session.target_mocap] = frame.targets
            mujoco.mj_kinematics(model, data)  # the targets' frames, where they are drawn from
            meshes = [session.skin(data, "lbs" if side_by_side else skinning)]
            labels = ["LBS", "DQS"] if side_by_side else [""]
            if side_by_side:
                meshes.append(session.skin(data, "dqs"))
            save_image(renderer.frame(data, meshes, labels, extra), directory / FRAME_NAME.format(number))
    finally:
        renderer.close()
        model.body_pos[:] = root
    remove_stale_frames(directory, frames)
    elapsed = time.perf_counter() - start
    movie = Path(mp4) if mp4 is not None else None
    if movie is not None:
        encode_mp4(directory, FPS, movie)
    width = 2 * WIDTH if side_by_side else WIDTH
    return RenderSummary(frames, directory, elapsed, renderer.offscreen.backend, (width, HEIGHT), 0.0, movie)


def render_robot_clip(
    scene: RobotScene,
    clip: Clip,
    directory: str | Path,
    *,
    mp4: str | Path | None = None,
    show_progress: bool = True,
    backend: str | None = None,
    camera: str | None = None,
    beside: tuple[Callable[[float], FloatArray], IntArray] | None = None,
) -> RenderSummary:
    """Render ``clip`` on a robot (:mod:`~kinrig.scene.robot`: its own geoms and meshes, no skin) resampled to
    15 fps into ``directory``, as :func:`render_clip` renders a character; ``camera`` and ``beside`` as there
    (positions in the world frame; the figure stands to the robot's right on screen, along the camera's right
    (sin a, −cos a, 0), a the camera's azimuth, and the camera frames both)."""
    frames_clip = _course_frames(clip, mp4)
    frames = frames_clip.num_frames
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model = scene.model
    data = scene.new_data()
    poses = scene.poses(frames_clip)
    view = scene.camera(WIDTH / HEIGHT)
    track = clip_track(clip, np.eye(3), scene.root_position(), scene.size(), camera)
    figure = None
    if beside is not None:
        azimuth = np.radians(view.azimuth)
        right = np.array([np.sin(azimuth), -np.cos(azimuth), 0.0])
        figure = StickFigure(beside, scene.corners(), frames_clip, np.eye(3), right)
        shifts = np.zeros((frames, 3))
        if track is not None:
            shifts = np.array([track.offset(float(t)) for t in frames_clip.times])
        view = default_camera(model, figure.fit_points(shifts), WIDTH / HEIGHT, view.azimuth)
    lookat = view.lookat.copy()
    offscreen = Offscreen(model, WIDTH, HEIGHT, backend)
    offscreen.option = mujoco.MjvOption()  # MuJoCo's default geom groups (the robot's own), no sites
    offscreen.option.sitegroup[:] = 0
    viewport = mujoco.MjrRect(0, 0, WIDTH, HEIGHT)
    start = time.perf_counter()
    try:
        for number in progress(range(frames), frames, f"rendering {directory}", enabled=show_progress):
            if track is not None:
                view.lookat[:] = lookat + track.offset(float(frames_clip.times[number]))
            data.qpos[:] = poses[number]
            mujoco.mj_kinematics(model, data)
            extra = None if figure is None else figure.drawer(float(frames_clip.times[number]))
            offscreen.draw(data, view, viewport, extra=extra)
            save_image(offscreen.read(), directory / FRAME_NAME.format(number))
    finally:
        offscreen.close()
    remove_stale_frames(directory, frames)
    elapsed = time.perf_counter() - start
    movie = Path(mp4) if mp4 is not None else None
    if movie is not None:
        encode_mp4(directory, FPS, movie)
    return RenderSummary(frames, directory, elapsed, offscreen.backend, (WIDTH, HEIGHT), 0.0, movie)
