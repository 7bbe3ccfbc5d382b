"""Clips: recording beside the viewer's pipeline, glTF export and reading back, against rendering, in one run.

    tools/bench.py clip [--json] [--seconds S] [--frames N]

On the bundled critter, a target sweeping a circle (as ``tools/bench.py view``):

- ``record``: the viewer's pose pipeline (targets → IK → skinning, ``Session.step``) back to back for S seconds,
  with every pose appended to a :class:`~kinrig.io.clip.ClipRecorder`, beside the same pipeline without recording
  (the peer), interleaved, best of 3 each: poses/s of each, and the cost of one ``append`` alone;
- ``export``: an N-frame clip (default 600, 15 fps: the course's longest animation) as a glTF 2.0 ``.glb``
  (``gltf_document`` + ``write_gltf``), best of 5, and the file's size; also the whole ``kinrig export``
  command (a new process: imports, bundle, weights, export);
- ``read``: ``read_clip`` of that clip's CSV (validation included), best of 3, and its size;
- ``render15``: rendering 15 frames of the clip as ``kinrig render --clip`` does (pose, skinning, 800x600
  EGL render, JPEG encoding to memory): the peer the issue names. Goal: export < render15.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import kinrig
from bench import characters
from bench.figures import Table, cell, pick, ratio
from bench.timing import loop_rate, repeat
from kinrig.io.clip import Clip, ClipRecorder, read_clip
from kinrig.io.gltf import Z_UP_TO_Y_UP, gltf_document, write_gltf
from kinrig.render.offscreen import FrameRenderer
from kinrig.scene.character import Character
from kinrig.scene.session import Session
from kinrig.scene.stage import upright_turn


def pipeline(character: Character, seconds: float, recorder: ClipRecorder | None) -> float:
    """Poses/s of Session.step for ``seconds`` (each pose appended to ``recorder`` if given)."""
    session = Session(character)
    data = session.new_data()
    rest, size = session.rest_targets(), character.size()

    def step(t: float) -> None:
        frame = session.step(data, characters.circle(rest, size, t))
        if recorder is not None:
            recorder.append(time.perf_counter(), frame.qpos)  # one clock across the three runs

    return loop_rate(step, seconds)


def append_us(character: Character, count: int = 20000) -> float:
    recorder = ClipRecorder(character.model)
    qpos = character.model.qpos0.copy()
    start = time.perf_counter()
    for k in range(count):
        recorder.append(float(k), qpos)
    return 1e6 * (time.perf_counter() - start) / count


def make_clip(character: Character, frames: int) -> Clip:
    """``frames`` poses of the circle at 15 fps, solved by the pipeline."""
    session = Session(character)
    data = session.new_data()
    rest, size = session.rest_targets(), character.size()
    recorder = ClipRecorder(character.model)
    for k in range(frames):
        targets = characters.circle(rest, size, k / 15.0)
        recorder.append(k / 15.0, session.step(data, targets, skin=False).qpos)
    return recorder.clip(character=character.source)


def export_seconds(character: Character, clip: Clip, path: Path, rounds: int = 5) -> tuple[float, int]:
    """(fastest seconds of ``rounds`` exports as .glb, the file's size in bytes)."""
    rig = character.rig
    turn = Z_UP_TO_Y_UP @ upright_turn(rig.vertices)[0]

    def export() -> int:
        euler = clip.qpos[:, character.index.qpos]
        document, binary = gltf_document(rig, turn=turn, times=clip.times, euler=euler, root=clip.root)
        return write_gltf(path, document, binary)

    runs = repeat(export, rounds)
    return runs.best, runs.result


def read_seconds(character: Character, path: Path, rounds: int = 3) -> float:
    return repeat(lambda: read_clip(path, character.model), rounds).best


def render_seconds(character: Character, clip: Clip, frames: int = 15) -> float:
    from PIL import Image

    session = Session(character)
    data = session.new_data()
    renderer = FrameRenderer(character)
    try:
        renderer.frame(data, [session.skin(data)], [""])  # warm-up: the context, the first frame
        start = time.perf_counter()
        for k in range(frames):
            clip.apply(data, k, character.model)
            frame = session.pose_frame(data, skin=False)
            data.mocap_pos[session.target_mocap] = frame.targets
            pixels = renderer.frame(data, [session.skin(data)], [""])
            Image.fromarray(pixels).save(io.BytesIO(), format="JPEG", quality=92)
        return time.perf_counter() - start
    finally:
        renderer.close()


def command_seconds(clip_path: Path, out: Path) -> float:
    """The whole ``kinrig export`` command, a new process importing the kinrig measured here."""
    env = dict(os.environ, PYTHONPATH=str(Path(kinrig.__file__).resolve().parents[1]))
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "kinrig", "export", "--clip", str(clip_path), "-o", str(out)],
        check=True,
        env=env,
        capture_output=True,
    )
    return time.perf_counter() - start


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py clip", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seconds", type=float, default=3.0, help="pipeline time per case (default 3)")
    parser.add_argument("--frames", type=int, default=600, help="frames of the exported clip (default 600)")
    args = parser.parse_args(argv)
    character = characters.character("critter")
    recorder = ClipRecorder(character.model)
    result: dict[str, Any] = {"character": "critter", "vertices": int(character.rig.vertices.shape[0])}
    pipeline(character, 0.5, None)  # warm-up (first solves, caches)
    plain = recorded = 0.0
    for _ in range(3):  # interleaved, best of 3: the machine's load drifts
        plain = max(plain, pipeline(character, args.seconds / 3, None))
        recorded = max(recorded, pipeline(character, args.seconds / 3, recorder))
    result["record"] = {
        "pipeline_hz": round(plain, 1),
        "recording_hz": round(recorded, 1),
        "poses_recorded": len(recorder),
        "append_us": round(append_us(character), 2),
    }
    clip = make_clip(character, args.frames)
    with tempfile.TemporaryDirectory() as folder:
        clip_path, glb = Path(folder) / "clip.csv", Path(folder) / "clip.glb"
        clip.write(clip_path)
        export_s, size = export_seconds(character, clip, glb)
        result["export"] = {
            "frames": clip.num_frames,
            "seconds": round(export_s, 4),
            "glb_mb": round(size / 1e6, 3),
            "command_s": round(command_seconds(clip_path, Path(folder) / "cmd.glb"), 2),
        }
        result["read"] = {
            "seconds": round(read_seconds(character, clip_path), 4),
            "csv_mb": round(clip_path.stat().st_size / 1e6, 3),
        }
    render15 = render_seconds(character, clip)
    result["render15_s"] = round(render15, 3)
    result["export_over_render15"] = round(export_s / render15, 3)
    if args.json:
        print(json.dumps(result))
        return 0
    r, e, d = result["record"], result["export"], result["read"]
    print(f"critter ({result['vertices']:,} vertices), {e['frames']}-frame clip at 15 fps")
    print(
        f"record   pipeline {r['pipeline_hz']:.0f} poses/s, recording {r['recording_hz']:.0f} poses/s "
        f"({r['poses_recorded']} recorded); one append {r['append_us']:.1f} µs"
    )
    print(
        f"export   {1e3 * e['seconds']:.0f} ms, {e['glb_mb']:.2f} MB .glb; "
        f"the whole 'kinrig export' command {e['command_s']:.2f} s"
    )
    print(f"read     {1e3 * d['seconds']:.0f} ms ({d['csv_mb']:.2f} MB CSV)")
    print(f"render   15 frames {1e3 * render15:.0f} ms; export / render15 = {result['export_over_render15']:.2f}")
    return 0


def table(result: dict[str, Any]) -> Table:
    record, export, read = result["record"], result["export"], result["read"]
    row = [
        cell(record["pipeline_hz"], 0),
        cell(record["recording_hz"], 0),
        cell(record["append_us"], 1),
        cell(1e3 * export["seconds"], 0),
        cell(export["glb_mb"], 2),
        cell(export["command_s"], 2),
        cell(1e3 * read["seconds"], 0),
        cell(1e3 * result["render15_s"], 0),
        ratio(result["export_over_render15"]),
    ]
    return Table(
        ["pipeline poses/s", "recording poses/s", "append µs", f"export {export['frames']} frames ms", "glb MB",
         "`kinrig export` s", "read CSV ms", "render 15 frames ms", "export / render15"],
        [row],
        f"The critter ({result['vertices']:,} vertices). Goals: recording costs the pipeline nothing measurable; "
        "export / render15 < 1.",
    )  # fmt: skip


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "pipeline_hz", "recording_hz", "export.seconds", "read.seconds", "export_over_render15")
