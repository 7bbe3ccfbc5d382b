"""``kinrig convert``: a rig bundle to an MJCF model."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinrig.commands import add_limits_argument
from kinrig.core.errors import InputError, KinrigError
from kinrig.io.model import write_model
from kinrig.io.paths import default_bundle
from kinrig.io.rigs import load_rig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "convert",
        help="convert a skin.config bundle to an MJCF model",
        description="Convert a CS520 rig bundle (skin.config) to an MJCF model: a body per joint with three "
        "hinges in its rotate order (qpos = Euler angles in radians), a site per joint, a mocap target per IK "
        "handle, a 'rest' keyframe and the mesh inlined (see docs/mjcf.md, the naming contract). The file opens in "
        "stock MuJoCo: python -m mujoco.viewer --mjcf MODEL.xml",
    )
    parser.add_argument(
        "config",
        nargs="?",
        type=Path,
        help="skin.config or a skinned CHARACTER.glb/.gltf (default: the bundled character)",
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="MJCF file to write")
    parser.add_argument("--no-mesh", action="store_true", help="leave the mesh out (skeleton only)")
    add_limits_argument(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    source = args.config or default_bundle()
    rig = load_rig(source, args.limits)
    try:
        write_model(rig, args.output, mesh=not args.no_mesh)
    except InputError:
        raise
    except KinrigError as err:  # MuJoCo refuses the model (a degenerate mesh): say which file it came from
        raise InputError(source, str(err)) from None
    print(
        f"wrote {args.output} ({rig.num_joints} joints, {len(rig.handles)} handles, "
        f"{0 if args.no_mesh else rig.vertices.shape[0]} mesh vertices)"
    )
    return 0
