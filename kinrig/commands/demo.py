"""``kinrig demo``: the whole mission on the bundled character, with no arguments.

Scripted handle drags → IK → skinning → a servo puppet on an emulated Protocol 2.0 bus → an animation rendered
offscreen (and an LBS/DQS side-by-side). With a display it opens the viewer instead, mirroring to the emulated
puppet; ``--headless`` forces the offscreen path.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import textwrap
import time
from pathlib import Path

import numpy as np

from kinrig.io.atomic import write_text_atomic
from kinrig.io.paths import default_bundle, puppet_config

PUPPET_CONFIG = "critter"  # the bundled puppet config, hardware/critter.toml
TICKS_PER_TURN = 4096


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run the whole pipeline on the bundled character (IK, skinning, servo puppet, rendering)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Run kinrig end to end on the bundled character: scripted handle drags (a circle, a reach, a wave) "
            "are solved by IK, the mesh is skinned, every pose is mirrored to a 12-servo Dynamixel puppet on an "
            "emulated bus (a pseudo-terminal, through the real dynamixel-sdk), and the animation is rendered "
            "offscreen to DIR/frames/*.jpg (800x600, 15 fps), DIR/side_by_side/*.jpg (LBS left, DQS right) and, "
            "with ffmpeg, DIR/demo.mp4. Prints a summary and writes it to DIR/summary.json. With a display (and "
            "without --headless) it opens the interactive viewer mirroring to the emulated puppet instead.",
            width=100,
        ),
    )
    parser.add_argument("-o", "--output", type=Path, default=Path("kinrig-demo"), help="folder (default ./kinrig-demo)")
    parser.add_argument("--headless", action="store_true", help="offscreen rendering even when a display exists")
    parser.add_argument("--seconds", type=float, default=6.0, help="length of the scripted animation (default 6)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.headless and os.environ.get("DISPLAY"):
        return _interactive()
    return _headless(args.output, args.seconds, not args.no_progress)


def _interactive() -> int:
    from kinrig.scene.character import load_character
    from kinrig.servo import EmulatedBus, load_puppet_config
    from kinrig.viewer.app import ViewerOptions, require_display, view

    require_display()
    config = load_puppet_config(puppet_config(PUPPET_CONFIG))
    character = load_character(config.character or default_bundle())
    with EmulatedBus.for_config(config, process=True) as bus:
        print(f"kinrig demo: viewer on the bundled character, mirrored to an emulated puppet on {bus.port}")
        return view(character, ViewerOptions(puppet=puppet_config(PUPPET_CONFIG), port=str(bus.port)))


def _headless(output: Path, seconds: float, show_progress: bool) -> int:
    from kinrig.render.offscreen import render_animation
    from kinrig.scene.character import load_character
    from kinrig.scene.script import demo_script, limb_lengths
    from kinrig.scene.session import Frame
    from kinrig.servo import EmulatedBus, Mirror, load_puppet_config

    started = time.perf_counter()
    character = load_character(default_bundle(), verbose=show_progress)
    script = demo_script(limb_lengths(character.rig), seconds=seconds)
    config = load_puppet_config(puppet_config(PUPPET_CONFIG))
    solve_times: list[float] = []
    last_qpos: list[np.ndarray] = []
    movie = output / "demo.mp4" if shutil.which("ffmpeg") else None

    with EmulatedBus.for_config(config, process=True) as bus:
        mirror = Mirror(config, bus.port).bind(character.model)

        def mirror_frame(frame: Frame) -> None:
            # The mirror starts at the first frame, once the renderer exists: making its GL context holds the
            # GIL for about half a second, which would starve the bus past the servos' Bus Watchdog.
            if not last_qpos:
                mirror.start()
            solve_times.append(frame.ik_seconds + frame.skin_seconds)
            mirror.submit(frame.qpos)
            last_qpos[:] = [frame.qpos]

        try:
            summary = render_animation(
                character, script, output / "frames", mp4=movie, show_progress=show_progress, on_frame=mirror_frame
            )
            moving = mirror.stats()
            settled = mirror.settle(last_qpos[0], timeout=5.0)  # the servos catch up with the last pose
            stats = mirror.stats()
        finally:
            mirror.stop()
    side = render_animation(character, script, output / "side_by_side", side_by_side=True, show_progress=show_progress)
    degrees_per_tick = 360.0 / TICKS_PER_TURN
    name = character.source.parent.name
    report = {
        "character": str(character.source),
        "frames": summary.frames,
        "frame_size": list(summary.size),
        "ik_max_error": summary.max_error,
        "ik_max_error_relative": summary.max_error / character.size(),
        "pipeline_hz": len(solve_times) / max(sum(solve_times), 1e-9),
        "render_frames_per_s": summary.frames / max(summary.seconds, 1e-9),
        "servo_cycles": stats["cycles"],
        "servo_faults": int(sum(stats["faults"].values())),
        "servo_faults_by_kind": {kind: int(count) for kind, count in stats["faults"].items() if count},
        "servo_tracking_error_deg_during": float(moving["max_tracking_error_ticks"]) * degrees_per_tick,
        "servo_tracking_error_deg_settled": float(stats["tracking_error_ticks"]) * degrees_per_tick,
        "servo_settled": bool(settled),
        "frames_dir": str(summary.directory),
        "side_by_side_dir": str(side.directory),
        "mp4": str(summary.mp4) if summary.mp4 else None,
        "seconds": time.perf_counter() - started,
    }
    write_text_atomic(output / "summary.json", json.dumps(report, indent=2) + "\n")
    print(
        f"kinrig demo: {report['frames']} frames {summary.size[0]}x{summary.size[1]} of {name}; "
        f"IK error ≤ {report['ik_max_error_relative']:.1e} of its size; IK+skinning {report['pipeline_hz']:.0f} "
        f"poses/s, rendering {report['render_frames_per_s']:.1f} frames/s\n"
        f"  puppet: 12 emulated servos, {report['servo_cycles']} bus cycles, {report['servo_faults']} faults"
        + "".join(f" ({kind}: {count})" for kind, count in report["servo_faults_by_kind"].items())
        + ", "
        f"tracking error {report['servo_tracking_error_deg_during']:.2f}° while moving, "
        f"{report['servo_tracking_error_deg_settled']:.2f}° settled\n"
        f"  files: {summary.directory}/ (animation), {side.directory}/ (LBS | DQS)"
        + (f", {summary.mp4}" if summary.mp4 else "")
        + f", {output / 'summary.json'}  [{report['seconds']:.0f} s]"
    )
    return 0
