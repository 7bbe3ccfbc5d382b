"""``kinrig import-clip``: a glTF character's own animation as a kinrig clip."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import-clip",
        help="turn a glTF character's animation into a kinrig clip (CSV)",
        description="Read a skinned glTF 2.0 character (.glb/.gltf) and write one of its animations as a kinrig "
        "clip: each joint's Euler angles in degrees (its rotate order, about the rig's rest, which is the skin's "
        "bind pose) and the root joint's translation, at the animation's keyframe times from 0. A joint the "
        "animation moves off its bind offset keeps its bone length (the gap is written in the clip's header). "
        "'kinrig export CHARACTER.glb --clip clip.csv' plays it back.",
    )
    parser.add_argument("character", type=Path, help="CHARACTER.glb or CHARACTER.gltf with a skin")
    parser.add_argument("--animation", metavar="NAME", help="the animation's name or index (default: the first)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the clip CSV to write")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from kinrig.io.gltf_import import animation_clip

    found = animation_clip(args.character, args.animation)
    clip = found.clip
    found.clip.write(args.output)
    print(
        f"wrote {args.output}: animation '{found.name}', {clip.num_frames} frames ({clip.duration:.2f} s) of "
        f"{len(clip.dofs) // 3} joints"
    )
    if found.stretch > 1e-6 * found.size:
        print(f"note: {clip.metadata[-1]}")
    return 0
