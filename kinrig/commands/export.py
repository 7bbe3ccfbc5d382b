"""``kinrig export``: the character (and a clip or a pose) as glTF 2.0 for other tools."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kinrig.commands import add_limits_argument
from kinrig.core.arrays import FloatArray
from kinrig.core.errors import InputError, KinrigError
from kinrig.core.rig import Rig
from kinrig.io.atomic import write_text_atomic
from kinrig.io.textfile import read_text

if TYPE_CHECKING:
    from kinrig.scene.robot import RobotScene

FORMATS = (".glb", ".gltf", ".bvh")
#: Frame rate of a BVH of a clip without one (BVH frames are evenly spaced).
BVH_FPS = 30.0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write the character as a skinned glTF 2.0 mesh (.glb/.gltf), with a clip as its animation",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Write the character as glTF 2.0 (binary .glb, or .gltf with the buffer embedded): the skinned "
            "mesh (positions, normals, triangles, the 4 largest skinning weights per vertex, or 8 in two sets when a "
            "vertex has more than 4), one node per rig "
            "joint with its rest local transform (joint orient x rest Euler), inverse bind matrices, and with "
            "--clip one animation (each joint's rotation and the root's translation at the clip's frames). "
            "glTF is y-up: z-up characters are turned (-90 degrees about x) as kinrig's viewer stands them. "
            "Without --clip the nodes hold the rest pose, or the pose of --pose. -o OUT.bvh writes the skeleton "
            "and the clip as BVH (each joint's channels in its rotate order, the joint orient folded in; a clip "
            "without a frame rate is resampled to 30 fps). A robot's MJCF is written as rigid parts: one node per body "
            "(the body tree), each drawn geom a mesh, --clip as the nodes' animation.",
            width=100,
        ),
        epilog="examples:\n"
        "  kinrig render --demo --clip /tmp/c.csv -o /tmp/r\n"
        "  kinrig export --clip /tmp/c.csv -o /tmp/c.glb\n"
        "  kinrig solve --targets T.txt -o pose.txt && kinrig export --pose pose.txt -o posed.gltf\n",
    )
    parser.add_argument(
        "character",
        nargs="?",
        type=Path,
        help="skin.config (or its folder), a skinned CHARACTER.glb/.gltf, a MODEL.xml, or a robot's MJCF (glTF of "
        "its rigid parts, one node per body) (default: the clip's character, else the bundled one)",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--clip", type=Path, help="clip to export as the animation (kinrig's clip CSV)")
    source.add_argument(
        "--pose", type=Path, help="a 'kinrig solve' output (the Euler block, or a whole jointRestTransforms.txt)"
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        action="append",
        required=True,
        help="OUT.glb, OUT.gltf or OUT.bvh (repeat -o for several)",
    )
    add_limits_argument(parser)
    parser.set_defaults(run=run)


def read_pose(path: Path, rig: Rig) -> FloatArray:
    """(n, 3) Euler angles in degrees from a ``kinrig solve`` output: 3n numbers (the rest-Euler block), or a
    whole jointRestTransforms.txt (its Euler block is taken); InputError ``file:line`` otherwise."""
    n = rig.num_joints
    text = read_text(path, "pose file")
    tokens = [(token, number) for number, line in enumerate(text.splitlines(), 1) for token in line.split()]
    if len(tokens) == 3 * n:
        chosen = tokens
    elif len(tokens) in (9 * n, 10 * n):
        chosen = tokens[3 * n : 6 * n]
    else:
        raise InputError(
            path, f"expected {3 * n} Euler angles ({n} joints x 3) or a jointRestTransforms file, got {len(tokens)}"
        )
    values = np.empty(3 * n)
    for k, (token, number) in enumerate(chosen):
        try:
            values[k] = float(token)
        except ValueError:
            raise InputError(path, f"{token!r} is not a number", number) from None
        if not np.isfinite(values[k]):
            raise InputError(path, f"{token!r} is not finite", number)
    return values.reshape(n, 3)


def export_turn(rig: Rig, source: str | Path) -> FloatArray:
    """G: the turn a character is exported with, as the viewer stands it, then to glTF's y-up (docs/formats.md):
    I for a glTF character (already y-up)."""
    from kinrig.io.gltf import Z_UP_TO_Y_UP
    from kinrig.scene.character import character_turn

    return Z_UP_TO_Y_UP @ character_turn(rig, source)[0]


def run(args: argparse.Namespace) -> int:
    from kinrig.io.bvh_export import bvh_text
    from kinrig.io.clip import clip_character, read_clip
    from kinrig.io.gltf import Z_UP_TO_Y_UP, gltf_document, write_gltf
    from kinrig.io.paths import default_bundle
    from kinrig.scene.character import load_scene
    from kinrig.scene.robot import RobotScene

    outputs: list[Path] = args.output
    for output in outputs:
        if output.suffix.lower() not in FORMATS:
            raise KinrigError(f"-o {output}: the file must end in {', '.join(FORMATS)}")
    named = clip_character(args.clip) if args.clip is not None and args.character is None else None
    source = args.character or named or default_bundle()
    character = load_scene(source, limits=args.limits)
    if isinstance(character, RobotScene):
        return _export_robot(args, character)
    rig = character.rig
    turn = Z_UP_TO_Y_UP @ character.turn
    clip = read_clip(args.clip, character.model) if args.clip is not None else None
    pose = np.radians(read_pose(args.pose, rig)) if args.pose is not None else np.radians(rig.rest_euler_deg)
    name = Path(character.source).parent.name or "kinrig"
    for output in outputs:
        if output.suffix.lower() == ".bvh":
            if clip is None:
                text = bvh_text(rig, pose[None], 1.0 / BVH_FPS, turn=turn)
            else:
                even = clip.resample(clip.fps or BVH_FPS)
                euler = even.qpos[:, character.index.qpos]
                text = bvh_text(rig, euler, 1.0 / (clip.fps or BVH_FPS), turn=turn, root=even.root)
            write_text_atomic(output, text)
            size = len(text.encode())
        else:
            options: dict = {"pose": pose}
            if clip is not None:
                options = {"times": clip.times, "euler": clip.qpos[:, character.index.qpos], "root": clip.root}
            document, binary = gltf_document(rig, turn=turn, name=name, **options)
            size = write_gltf(output, document, binary)
        what = "the rest pose" if args.pose is None else f"the pose of {args.pose}"
        if clip is not None:
            what = f"{clip.num_frames} frames ({clip.duration:.2f} s) of {args.clip}"
        mesh = "" if output.suffix.lower() == ".bvh" else f"{rig.vertices.shape[0]:,} vertices, "
        print(f"wrote {output}: {mesh}{rig.num_joints} joints, {what}; {size / 1e6:.2f} MB")
    return 0


def _export_robot(args: argparse.Namespace, scene: RobotScene) -> int:
    """``export ROBOT.xml [--clip CLIP] -o OUT.glb``: rigid parts, one node per body (:mod:`kinrig.io.gltf_robot`)."""
    from kinrig.io.clip import read_clip
    from kinrig.io.gltf import write_gltf
    from kinrig.io.gltf_robot import robot_gltf_document
    from kinrig.scene.robot import drawn_geoms

    if args.pose is not None:
        raise KinrigError(f"--pose reads a rig's Euler angles; for {scene.source} give --clip CLIP")
    outputs: list[Path] = args.output
    for output in outputs:
        if output.suffix.lower() == ".bvh":
            raise KinrigError(f"-o {output}: a robot is exported as glTF (.glb or .gltf)")
    clip = read_clip(args.clip, scene.model) if args.clip is not None else None
    geoms = drawn_geoms(scene.model)
    name = scene.source.stem
    if clip is None:
        document, binary = robot_gltf_document(scene.model, scene.robot.posture, geoms, name=name)
        what = f"the posture ({scene.robot.posture_name})"
    else:
        document, binary = robot_gltf_document(scene.model, scene.poses(clip), geoms, times=clip.times, name=name)
        what = f"{clip.num_frames} frames ({clip.duration:.2f} s) of {args.clip}"
    for output in outputs:
        size = write_gltf(output, document, binary)
        print(f"wrote {output}: {scene.model.nbody - 1} bodies, {len(geoms)} geoms, {what}; {size / 1e6:.2f} MB")
    return 0
