"""``kinrig render``: a scripted animation, solved frame by frame, rendered offscreen to JPEG frames."""

from __future__ import annotations

import argparse
import tempfile
import textwrap
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from kinrig.commands import add_limits_argument
from kinrig.core.errors import KinrigError
from kinrig.ik import METHODS as IK_METHODS
from kinrig.io.paths import default_bundle
from kinrig.scene.camera import CAMERAS
from kinrig.scene.robot import RobotScene
from kinrig.scene.session import Frame
from kinrig.skinning import METHODS as SKINNING_METHODS

if TYPE_CHECKING:
    from collections.abc import Callable

    from kinrig.core.arrays import FloatArray, IntArray
    from kinrig.io.clip import Clip
    from kinrig.render.offscreen import RenderSummary


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "render",
        help="render a scripted animation offscreen to 800x600 JPEG frames (and an MP4)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Move the IK handles along a script (a circle, a reach, a wave: see docs/viewer.md, "
            "'Animation scripts'), solve IK and skin every frame, and render offscreen (EGL, else OSMesa; "
            "MUJOCO_GL=egl|osmesa chooses) to DIR/000.jpg, 001.jpg, ...: 800x600 at 15 fps, at most 600 frames "
            "(the course's animation format). No display needed. A robot's MJCF plays --clip CLIP (its joints by "
            "name) or --demo (each hinge a sinusoid inside its range) with its own geoms and meshes; -o OUT.mp4 "
            "writes the movie alone.",
            width=100,
        ),
        epilog="script format (TOML):\n"
        "  seconds = 6\n"
        "  [[move]]\n"
        "  handle = 0            # or: joint = 15\n"
        '  motion = "circle"     # circle | reach | wave\n'
        "  radius = 0.08         # lengths in character sizes\n"
        '  plane = "xz"          # x right, y away from the camera, z up\n'
        "  period = 3.0\n",
    )
    parser.add_argument(
        "character",
        nargs="?",
        type=Path,
        help="skin.config (or its folder), a skinned CHARACTER.glb/.gltf, a MODEL.xml, or a robot's MJCF (its own "
        "geoms; --clip or --demo) (default: the clip's character, else the bundled one)",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--script", type=Path, help="animation script (TOML)")
    source.add_argument("--demo", action="store_true", help="the built-in 6 s script: a circle, a reach, a wave")
    parser.add_argument(
        "--clip",
        type=Path,
        help="with --script/--demo: also write the animation's clip (CSV) here; alone: render this clip at 15 fps",
    )
    parser.add_argument(
        "--side-by-side-source",
        type=Path,
        metavar="MOTION.bvh",
        help="with --clip from 'kinrig retarget': draw that BVH's skeleton beside the character (or robot), same frame",
    )
    parser.add_argument(
        "--camera",
        choices=CAMERAS,
        help="with --clip CLIP: follow the root's travel (track) or not (fixed); default: track when the clip "
        "moves its root",
    )
    parser.add_argument(
        "-o", "--output", type=Path, required=True, help="folder for the JPEG frames, or OUT.mp4 for the movie alone"
    )
    parser.add_argument(
        "--handles", help="IK handles: joint ids and vertices v<N>, e.g. 15,19,v1234 (joint ids replace the bundle's)"
    )
    parser.add_argument("--skinning", choices=SKINNING_METHODS, default="lbs", help="skinning method (default lbs)")
    parser.add_argument("--ik", choices=IK_METHODS, default="dls", help="IK method (default dls)")
    parser.add_argument("--side-by-side", action="store_true", help="1600x600 frames: LBS left, DQS right")
    parser.add_argument("--skeleton", action="store_true", help="draw the skeleton inside a translucent mesh")
    parser.add_argument("--mp4", type=Path, metavar="FILE", help="also encode the frames to FILE (needs ffmpeg)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_limits_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.output.suffix.lower() == ".mp4":  # the movie alone: frames in a temporary folder
        if args.mp4 is not None:
            raise KinrigError(f"-o {args.output} is the movie already: leave out --mp4")
        with tempfile.TemporaryDirectory(prefix="kinrig-frames-") as folder:
            return _run(args, Path(folder), args.output)
    return _run(args, args.output, args.mp4)


def _run(args: argparse.Namespace, output: Path, mp4: Path | None) -> int:
    from kinrig.io.clip import ClipRecorder, clip_character, read_clip
    from kinrig.render.offscreen import render_animation, render_clip
    from kinrig.scene.character import load_scene
    from kinrig.scene.script import demo_script, limb_lengths, load_script

    if not (args.script or args.demo or args.clip):
        raise KinrigError("give --script FILE.toml, --demo or --clip CLIP")
    named = clip_character(args.clip) if args.clip is not None and args.character is None else None
    source = args.character or named or default_bundle()  # as view and export: the clip's character
    character = load_scene(source, handles=args.handles, limits=args.limits)
    if isinstance(character, RobotScene):
        return _run_robot(args, character, output, mp4)
    options = dict(
        skinning=args.skinning,
        side_by_side=args.side_by_side,
        skeleton=args.skeleton,
        mp4=mp4,
        show_progress=not args.no_progress,
    )
    if args.side_by_side_source and (args.script or args.demo or not args.clip):
        raise KinrigError("--side-by-side-source goes with --clip CLIP (a clip written by 'kinrig retarget')")
    if args.camera and (args.script or args.demo):
        raise KinrigError("--camera goes with --clip CLIP (a script does not move the root)")
    if not (args.script or args.demo):
        clip = read_clip(args.clip, character.model)
        beside = None
        if args.side_by_side_source:
            beside = _source(clip, args.side_by_side_source)
        summary = render_clip(character, clip, output, beside=beside, camera=args.camera, **options)
        print(
            f"wrote {summary.frames} frames {summary.size[0]}x{summary.size[1]} of {args.clip} to "
            f"{_written(args, summary)} in {summary.seconds:.1f} s"
        )
        return 0
    if args.demo:
        script = demo_script(limb_lengths(character.rig))
    else:
        script = load_script(args.script, character.handles)
    recorder = ClipRecorder(character.model)

    def record(frame: Frame) -> None:
        recorder.append(len(recorder) / script.fps, frame.qpos)

    summary = render_animation(
        character,
        script,
        output,
        ik_method=args.ik,
        on_frame=record,
        **options,
    )
    if args.clip:
        made = "kinrig render --demo" if args.demo else f"kinrig render --script {args.script}"
        clip = recorder.clip(character=character.source, metadata=[f"made by: {made}"])
        replace(clip, fps=float(script.fps)).write(args.clip)
    movie = f", clip {args.clip}" if args.clip else ""
    print(
        f"wrote {summary.frames} frames {summary.size[0]}x{summary.size[1]} to {_written(args, summary)}{movie} "
        f"in {summary.seconds:.1f} s ({summary.frames / max(summary.seconds, 1e-9):.1f} frames/s, "
        f"{summary.backend}); largest handle error {summary.max_error:.3g}"
    )
    return 0


def _run_robot(args: argparse.Namespace, scene: RobotScene, output: Path, mp4: Path | None) -> int:
    """``render ROBOT.xml --clip CLIP | --demo [--clip OUT.csv]``: the robot's own geoms, no IK, no skin."""
    from kinrig.io.clip import read_clip
    from kinrig.render.offscreen import render_robot_clip
    from kinrig.scene.robot import demo_clip

    if args.script:
        raise KinrigError(f"{scene.source}: a robot plays --clip CLIP or --demo (scripts move a rig's IK handles)")
    for flag, given in (("--side-by-side", args.side_by_side), ("--skeleton", args.skeleton)):
        if given:
            raise KinrigError(f"{flag} needs a skinned character; {scene.source} is a robot")
    if args.side_by_side_source and args.demo:
        raise KinrigError("--side-by-side-source goes with --clip CLIP (a clip written by 'kinrig retarget')")
    beside = None
    if args.demo:
        clip = demo_clip(scene)
        if args.clip:
            clip.write(args.clip)
    else:
        clip = read_clip(args.clip, scene.model)
        if args.side_by_side_source:
            beside = _source(clip, args.side_by_side_source)
    summary = render_robot_clip(
        scene, clip, output, mp4=mp4, camera=args.camera, show_progress=not args.no_progress, beside=beside
    )
    what = "the robot's demo" if args.demo else str(args.clip)
    print(
        f"wrote {summary.frames} frames {summary.size[0]}x{summary.size[1]} of {what} on {scene.source} to "
        f"{_written(args, summary)} in {summary.seconds:.1f} s"
    )
    return 0


def _source(clip: Clip, bvh: Path) -> tuple[Callable[[float], FloatArray], IntArray]:
    """(positions at clip time t, parents) of the capture ``clip`` was retargeted from (``--side-by-side-source``)."""
    from kinrig.io.bvh import read_bvh
    from kinrig.retarget import SourceSkeleton

    source = SourceSkeleton.from_clip(clip, read_bvh(bvh))
    return source.at, source.parents


def _written(args: argparse.Namespace, summary: RenderSummary) -> str:
    """Where the frames (and the movie) went: ``-o OUT.mp4`` is the movie alone."""
    if args.output.suffix.lower() == ".mp4":
        return str(args.output)
    return f"{summary.directory}/" + (f", {summary.mp4}" if summary.mp4 else "")
