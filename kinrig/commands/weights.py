"""``kinrig weights``: automatic skinning weights (bone heat) for a bundle, in the course's weights format."""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

from kinrig.core.errors import BundleWarning, KinrigError
from kinrig.io.bundle import write_weights
from kinrig.io.paths import default_bundle
from kinrig.io.rigs import is_gltf, load_rig
from kinrig.skinning.weights import bone_heat_weights
from kinrig.skinning.weights.heat import DEFAULT_HEAT


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "weights",
        help="compute automatic skinning weights (bone heat diffusion)",
        description="Compute skinning weights for a rig bundle by bone heat diffusion (Baran & Popović 2007): "
        "each bone parent→child belongs to the parent joint (the course's convention; leaf joints get no "
        "weight), every vertex is heated by its nearest bone with strength c/d² (d its distance to that bone), "
        "and the weights solve (−Δ + H) w_j = H p_j on the mesh's cotangent Laplacian, one sparse factorisation "
        "for all joints. Weights are clipped to ≥ 0, cut to the largest --max-influences per vertex and "
        "normalised to sum 1. A vertex attaches only to a nearest bone it can see (the segment to the bone stays "
        "inside the mesh, tested by ray casting with MuJoCo); vertices that see none take their weights from their "
        "neighbours through the diffusion. The result is "
        "written atomically in the course's format (vertex count, joint count, 'vertex joint weight' lines); "
        "the bundle's own weights, if any, are ignored. Name the output in skin.config's "
        "*jointWeightsFilename to use it. For a glTF character, -o OUT.glb (or .gltf) writes the character "
        "itself with these weights (as 'kinrig export' writes it).",
    )
    parser.add_argument(
        "config",
        nargs="?",
        type=Path,
        help="skin.config or a skinned CHARACTER.glb/.gltf (default: the bundled character)",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        help="weights file to write, or OUT.glb/OUT.gltf: the character with its weights replaced",
    )
    parser.add_argument(
        "--max-influences", type=int, default=4, metavar="K", help="joints per vertex at most (default: 4)"
    )
    parser.add_argument(
        "--heat",
        type=float,
        default=DEFAULT_HEAT,
        metavar="C",
        help=f"heat constant c: larger is closer to rigid nearest-bone binding (default: {DEFAULT_HEAT:g})",
    )
    parser.add_argument(
        "--no-visibility",
        action="store_true",
        help="skip the visibility test: every vertex attaches to its Euclidean-nearest bones",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.max_influences < 1:
        raise KinrigError(f"--max-influences must be at least 1, got {args.max_influences}")
    if not args.heat > 0 or args.heat == float("inf"):
        raise KinrigError(f"--heat must be a positive number, got {args.heat}")
    if args.output.is_dir():
        raise KinrigError(f"{args.output}: is a directory; give the weights file name (-o DIR/jointWeights.txt)")
    config = args.config or default_bundle()
    with warnings.catch_warnings():
        # the bundle's own weights (missing, or renormalised) do not matter here: we replace them
        warnings.simplefilter("ignore", BundleWarning)
        rig = load_rig(config)
    start = time.perf_counter()
    weights = bone_heat_weights(
        rig, args.max_influences, progress=not args.quiet, heat=args.heat, visibility=not args.no_visibility
    )
    elapsed = time.perf_counter() - start
    try:
        if is_gltf(args.output):  # the character itself, its weights replaced
            from dataclasses import replace

            from kinrig.commands.export import export_turn
            from kinrig.io.gltf import gltf_document, write_gltf

            write_gltf(args.output, *gltf_document(replace(rig, weights=weights), turn=export_turn(rig, config)))
        else:
            write_weights(args.output, weights)
    except OSError as err:
        raise KinrigError(f"{args.output}: cannot write the weights file: {err.strerror or err}") from None
    print(
        f"wrote {args.output} ({weights.num_vertices} vertices, {weights.num_joints} joints, "
        f"{weights.vertex.size} weights, at most {args.max_influences} per vertex, {elapsed:.2f} s)"
    )
    return 0
