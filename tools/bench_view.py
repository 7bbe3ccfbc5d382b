"""Loop rates of ``kinrig view`` and ``kinrig render``, with and without the viewer, in the same run.

    tools/bench.py view [--json] [--seconds S] [--characters armadillo,dragon] [--no-viewer]

For each character a target sweeps a circle (radius 5 % of the size, one turn a second) and we measure:

- ``pipeline_hz``: targets → IK → skinning (``Session.step``) back to back, no viewer (the ceiling);
- ``offscreen_fps``: ``kinrig render``'s frame loop (IK, skinning, mesh upload, 800x600 EGL render, JPEG
  encoding to memory);
- with the passive viewer (under Xvfb if there is no display; skipped with ``--no-viewer`` or without Xvfb):
  ``display_hz`` (our display loop: sync, targets, picking), ``pose_hz`` (the worker's IK + skinning) and
  ``mesh_hz`` (meshes shown through ``update_mesh``) of our threaded design, beside the peer
  ``inline_hz``: the naive single loop sync → IK → skinning → write mesh → ``update_mesh`` → text, which the
  viewer's frame wait throttles.

The target is written into ``mocap_pos`` under the viewer's lock before each ``sync`` (no drag is active, so
the write stands), i.e. what a drag does, without a mouse.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from kinrig.paths import character_bundle
from kinrig.viewer.character import Character, load_character
from kinrig.viewer.render import FrameRenderer
from kinrig.viewer.session import Session
from kinrig.viewer.xvfb import start_xvfb


def circle(session: Session, t: float) -> np.ndarray:
    targets = session.rest_targets()
    radius = 0.05 * session.character.size()
    targets[0] += radius * np.array([np.cos(2 * np.pi * t) - 1.0, 0.0, np.sin(2 * np.pi * t)])
    return targets


def pipeline_rate(character: Character, seconds: float) -> dict[str, float]:
    session = Session(character)
    data = session.new_data()
    steps, start = 0, time.perf_counter()
    ik = skin = 0.0
    while (now := time.perf_counter()) - start < seconds:
        frame = session.step(data, circle(session, now - start))
        ik, skin, steps = ik + frame.ik_seconds, skin + frame.skin_seconds, steps + 1
    elapsed = time.perf_counter() - start
    return {"pipeline_hz": steps / elapsed, "ik_ms": 1e3 * ik / steps, "skin_ms": 1e3 * skin / steps}


def offscreen_rate(character: Character, seconds: float) -> float:
    from PIL import Image

    session = Session(character)
    data = session.new_data()
    renderer = FrameRenderer(character)
    frames, start = 0, time.perf_counter()
    try:
        while time.perf_counter() - start < seconds:
            targets = circle(session, frames / 15.0)
            data.mocap_pos[character.index.mocap] = targets
            frame = session.step(data, targets)
            pixels = renderer.frame(data, [(frame.positions, frame.normals)], [""])
            Image.fromarray(pixels).save(io.BytesIO(), format="JPEG", quality=92)
            frames += 1
    finally:
        renderer.close()
    return frames / (time.perf_counter() - start)


def viewer_rates(character: Character, seconds: float) -> dict[str, float]:
    """Our threaded viewer, then the inline peer, each for ``seconds`` with the target on its circle."""
    from kinrig.viewer.interactive import InteractiveViewer, ViewerOptions

    app = InteractiveViewer(character, ViewerOptions(quit_after=seconds))
    session = app.session
    start = time.perf_counter()
    plain_tick = app.tick

    def tick(viewer: Any) -> None:  # the drag, without a mouse
        with viewer.lock():
            app.data.mocap_pos[app.index.mocap] = circle(session, time.perf_counter() - start)
        plain_tick(viewer)

    app.tick = tick  # type: ignore[method-assign]
    samples: dict[str, float] = {}

    def sample() -> None:  # rates over the last second, just before the run ends
        time.sleep(max(seconds - 0.3, 0.5))
        presenter = app.presenter
        samples.update(
            display_hz=app.display_rate.rate,
            pose_hz=app.worker.rate.rate,
            mesh_hz=presenter.rate.rate if presenter is not None else 0.0,
        )

    sampler = threading.Thread(target=sample)
    sampler.start()
    app.run()
    sampler.join()
    samples["inline_hz"] = inline_rate(load_character(character.source, verbose=False), seconds)
    return samples


def inline_rate(character: Character, seconds: float) -> float:
    """The peer: everything in one loop, as if IK and skinning ran on the display path."""
    import mujoco.viewer

    from kinrig.viewer.scene import MeshWriter, SkeletonStyle, copy_camera, default_camera

    session = Session(character)
    data, work = session.new_data(), session.new_data()
    mesh = MeshWriter.of_skin(character.model)
    style = SkeletonStyle(character.model, character.index, character.rig.parents)
    style.set_skin(visible=True, translucent=True)
    viewer = mujoco.viewer.launch_passive(character.model, data, show_left_ui=False, show_right_ui=False)
    with viewer.lock():  # the same scene as ours: camera, skeleton, translucent skin, no shadows
        copy_camera(default_camera(character.model, character.vertices), viewer.cam)
        SkeletonStyle.show_skeleton(viewer.opt, True)
        viewer.user_scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    loops, start = 0, time.perf_counter()
    try:
        while viewer.is_running() and (now := time.perf_counter()) - start < seconds:
            viewer.sync()
            frame = session.step(work, circle(session, now - start))
            with viewer.lock():
                data.qpos[:] = frame.qpos
                data.mocap_pos[character.index.mocap] = frame.targets
                mujoco.mj_kinematics(character.model, data)
                mesh.write(frame.positions, frame.normals)
                viewer.user_scn.ngeom = 0
                style.add_skin(data, viewer.user_scn)
            viewer.update_mesh(mesh.mesh_id)
            viewer.set_texts([(None, None, f"{loops}", "")])
            loops += 1
    finally:
        viewer.close()
        time.sleep(0.5)
    return loops / (time.perf_counter() - start)


def with_display() -> subprocess.Popen[bytes] | None:
    """An Xvfb for the viewer when there is no display (None if there is one or Xvfb is missing)."""
    if os.environ.get("DISPLAY") or shutil.which("Xvfb") is None:
        return None
    server, os.environ["DISPLAY"] = start_xvfb()
    return server


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seconds", type=float, default=4.0, help="per measurement (default 4)")
    parser.add_argument("--characters", default="armadillo,dragon")
    parser.add_argument("--no-viewer", action="store_true", help="headless figures only")
    args = parser.parse_args(argv)
    server = None if args.no_viewer else with_display()
    results: dict[str, dict[str, float]] = {}
    try:
        for name in args.characters.split(","):
            character = load_character(character_bundle(name), verbose=False)
            figures = pipeline_rate(character, args.seconds)
            figures["offscreen_fps"] = offscreen_rate(character, args.seconds)
            if not args.no_viewer and os.environ.get("DISPLAY"):
                figures.update(viewer_rates(load_character(character.source, verbose=False), args.seconds))
            results[name] = figures
            if not args.json:
                print(f"{name}: " + ", ".join(f"{k} {v:.1f}" for k, v in figures.items()), flush=True)
    finally:
        if server is not None:
            import glfw

            glfw.terminate()  # let go of the X server before it goes away (else XIO: fatal IO error)
            server.terminate()
            server.wait()
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
