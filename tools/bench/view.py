"""Viewer and rendering: loop rates of ``kinrig view`` and ``kinrig render``, and the inline peer, in one run.

    tools/bench.py view [--json] [--seconds S] [--characters critter,armadillo,dragon] [--no-viewer]

For each character (the bundled critter, the course's armadillo and dragon by default) a target sweeps a
circle (radius 5 % of the size, one turn a second) and we measure:

- ``pipeline_hz``, ``ik_ms``, ``skin_ms``: targets → IK → skinning (``Session.step``) back to back on one
  ``MjData``, no viewer (the ceiling; the rest targets are computed once, not per step);
- ``offscreen_fps``: ``kinrig render``'s frame loop (IK, skinning, skin vertices written, 800x600 EGL render,
  JPEG encoding to memory);
- with the passive viewer (under Xvfb if there is no display; skipped with ``--no-viewer`` or without Xvfb):
  ``display_hz`` (syncs of our display loop: each hands the viewer a new scene), ``pose_hz`` (the worker's IK
  + skinning) and ``mesh_hz`` (syncs that carried a new skinned pose: distinct poses that reached the
  screen), with ``mesh_ratio`` = mesh_hz / display_hz; beside the peer ``inline_hz``: one loop sync → IK →
  skinning → write the skin, no worker thread.

The target (:func:`bench.characters.circle`) is written into ``mocap_pos`` under the viewer's lock before each
tick (no drag is active, so the write stands), i.e. what a drag does, without a mouse.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import time
from typing import Any

from bench import characters
from bench.characters import circle
from bench.figures import Table, cell, pick
from bench.timing import loop_rate
from kinrig.io.paths import DEFAULT_CHARACTER
from kinrig.render.offscreen import FrameRenderer
from kinrig.scene.character import Character, load_character
from kinrig.scene.session import Session

CHARACTERS = f"{DEFAULT_CHARACTER},armadillo,dragon"


def pipeline_rate(character: Character, seconds: float) -> dict[str, float]:
    session = Session(character)
    data = session.new_data()
    rest, size = session.rest_targets(), character.size()
    ik: list[float] = []
    skin: list[float] = []

    def step(t: float) -> None:
        frame = session.step(data, circle(rest, size, t))
        ik.append(frame.ik_seconds)
        skin.append(frame.skin_seconds)

    rate = loop_rate(step, seconds)
    steps = max(len(ik), 1)
    return {"pipeline_hz": rate, "ik_ms": 1e3 * sum(ik) / steps, "skin_ms": 1e3 * sum(skin) / steps}


def offscreen_rate(character: Character, seconds: float) -> float:
    """``kinrig render``'s loop: the target moves 1/15 s of its circle a frame (the render's frame rate)."""
    from PIL import Image

    session = Session(character)
    data = session.new_data()
    rest, size = session.rest_targets(), character.size()
    renderer = FrameRenderer(character)
    frames = [0]

    def frame(_: float) -> None:
        targets = circle(rest, size, frames[0] / 15.0)
        data.mocap_pos[session.target_mocap] = targets
        posed = session.step(data, targets)
        assert posed.positions is not None
        pixels = renderer.frame(data, [posed.positions], [""])
        Image.fromarray(pixels).save(io.BytesIO(), format="JPEG", quality=92)
        frames[0] += 1

    try:
        return loop_rate(frame, seconds)
    finally:
        renderer.close()


def viewer_rates(character: Character, seconds: float) -> dict[str, float]:
    """Our threaded viewer, then the inline peer, each for ``seconds`` with the target on its circle."""
    from kinrig.viewer.app import InteractiveViewer, ViewerOptions

    app = InteractiveViewer(character, ViewerOptions(handle_signals=False))
    rest, size = app.session.rest_targets(), character.size()
    plain_tick = app.tick
    samples: dict[str, float] = {}
    started: list[float] = []

    def tick(viewer: Any) -> None:  # the drag, without a mouse; timed from the first tick (the window is up)
        now = time.perf_counter()
        started[:] = started or [now]
        with viewer.lock():
            app.data.mocap_pos[app.session.target_mocap] = circle(rest, size, now - started[0])
        plain_tick(viewer)
        if now - started[0] >= seconds:  # rates over the last second, at the end of the run
            samples.update(app.rates())
            app.stop_requested = True

    app.tick = tick  # type: ignore[method-assign]
    with contextlib.redirect_stdout(sys.stderr):  # the viewer's banner: stdout stays the figures (--json)
        app.run()
    samples["mesh_ratio"] = samples["mesh_hz"] / max(samples["display_hz"], 1e-9)
    samples["inline_hz"] = inline_rate(load_character(character.source, verbose=False), seconds)
    return samples


def inline_rate(character: Character, seconds: float) -> float:
    """The peer: everything in one loop, IK and skinning on the display path."""
    import mujoco.viewer

    from kinrig.scene.display import SkeletonStyle, SkinDisplay, copy_camera, default_camera

    session = Session(character)
    data, work = session.new_data(), session.new_data()
    rest, size = session.rest_targets(), character.size()
    skin = SkinDisplay(character.model)
    style = SkeletonStyle(character.model, character.index, character.rig.parents)
    viewer = mujoco.viewer.launch_passive(character.model, data, show_left_ui=False, show_right_ui=False)
    with viewer.lock():  # the same scene as ours: camera, skeleton, translucent skin, no shadows
        copy_camera(default_camera(character.model, character.vertices), viewer.cam)
        SkeletonStyle.show_skeleton(viewer.opt, True)
        style.set_skin(viewer.opt, visible=True, translucent=True)
        viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    loops, start = 0, time.perf_counter()
    try:
        while viewer.is_running() and (now := time.perf_counter()) - start < seconds:
            frame = session.step(work, circle(rest, size, now - start))
            with viewer.lock():
                data.qpos[:] = frame.qpos
                data.mocap_pos[session.target_mocap] = frame.targets
                assert frame.positions is not None
                skin.write(frame.positions)
            viewer.sync()
            loops += 1
    finally:
        viewer.close()
        time.sleep(0.5)
    return loops / (time.perf_counter() - start)


def with_display() -> subprocess.Popen[bytes] | None:
    """An Xvfb for the viewer when there is no display (None if there is one or Xvfb is missing)."""
    if os.environ.get("DISPLAY") or shutil.which("Xvfb") is None:
        return None
    server, os.environ["DISPLAY"] = characters.test_helper("xvfb").start_xvfb()
    return server


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seconds", type=float, default=4.0, help="per measurement (default 4)")
    parser.add_argument("--characters", default=CHARACTERS, help=f"comma-separated (default {CHARACTERS})")
    parser.add_argument("--no-viewer", action="store_true", help="headless figures only")
    args = parser.parse_args(argv)
    server = None if args.no_viewer else with_display()
    results: dict[str, dict[str, float]] = {}
    try:
        for name in args.characters.split(","):
            character = characters.character(name)
            figures = pipeline_rate(character, args.seconds)
            figures["offscreen_fps"] = offscreen_rate(character, args.seconds)
            if not args.no_viewer and os.environ.get("DISPLAY"):
                figures.update(viewer_rates(load_character(character.source, verbose=False), args.seconds))
            results[name] = figures
            if not args.json:
                print(f"{name}: " + ", ".join(f"{k} {v:.2f}" for k, v in figures.items()), flush=True)
    finally:
        if server is not None:
            import glfw

            glfw.terminate()  # let go of the X server before it goes away (else XIO: fatal IO error)
            server.terminate()
            server.wait()
    if args.json:
        print(json.dumps(results))
    return 0


COLUMNS = {
    "pipeline_hz": ("pipeline Hz", 0),
    "ik_ms": ("IK ms", 2),
    "skin_ms": ("skin ms", 2),
    "offscreen_fps": ("offscreen fps", 1),
    "display_hz": ("display Hz", 1),
    "pose_hz": ("pose Hz", 1),
    "mesh_hz": ("mesh Hz", 1),
    "mesh_ratio": ("mesh / display", 2),
    "inline_hz": ("inline peer Hz", 1),
}


def table(result: dict[str, Any]) -> Table:
    rows = [[name] + [cell(f.get(key), digits) for key, (_, digits) in COLUMNS.items()] for name, f in result.items()]
    return Table(
        ["character"] + [label for label, _ in COLUMNS.values()],
        rows,
        "A target circles for 4 s per measurement; the viewer under Xvfb (llvmpipe). Goal: mesh / display = 1 "
        "(every displayed frame carries a new skinned pose).",
    )


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "pipeline_hz", "offscreen_fps", "display_hz", "mesh_ratio")
