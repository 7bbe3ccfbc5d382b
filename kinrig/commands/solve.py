"""``kinrig solve``: scripted posing — IK from a targets file to Euler angles in the course's layout."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np

from kinrig.commands import add_limits_argument
from kinrig.core.errors import InputError, KinrigError
from kinrig.core.mjcf import build_model
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig
from kinrig.core.rotations import ROTATE_ORDERS, euler_matrix, matrix_to_quat
from kinrig.ik import IKSolver, VertexHandle
from kinrig.ik.handles import Handle
from kinrig.ik.steps import METHODS
from kinrig.io.atomic import write_text_atomic
from kinrig.io.paths import default_bundle
from kinrig.io.rigs import load_rig
from kinrig.io.textfile import read_text

TARGETS_FORMAT = """\
targets file: one target per line, '#' starts a comment. Either every line is 'x y z' (world
coordinates, model units), one line per IK handle of the bundle (IKJointIDs) in their order, or every
line is 'HANDLE x y z' where HANDLE is a rig joint id (its origin goes to x y z) or 'v<N>' for mesh
vertex N (moved through its skin weights; the bundle needs weights). A joint handle's line may end with an
orientation for the joint's frame (world rotation of its global transform): 'quat qw qx qy qz' or
'euler ORDER a b c' (degrees, ORDER one of xyz yzx zxy xzy yxz zyx, the bundle's convention: for xyz
R = Rz Ry Rx). Handles marked 'orient' in jointInfo.txt or listed in --orient keep their rest orientation
unless their line gives one. Example:

    # joint 15 (a hand) up and turned 90 degrees about z, vertex 1234 forward
    15     0.30 1.25 0.10  euler xyz 0 0 90
    v1234  0.06 1.40 0.40

output: one line of 3n numbers, each joint's Euler angles x y z in degrees, joints in order: the
rest-Euler block of jointRestTransforms.txt (with --full, the whole jointRestTransforms.txt with that
block replaced). Exit status 0 when every handle reached its target within the tolerance, 1 when the
closest reachable pose was written instead, 2 on bad input."""


ROBOT_FORMAT = """\
a robot (ROBOT.xml): handles are bodies. 'x y z' lines: one per handle kinrig finds (kinrig inspect
ROBOT.xml lists them, in that order); 'BODY x y z' lines: those bodies are the handles (any body of the
robot). --pin and --orient take body names. The IK starts from the robot's posture with its free root
held there; the output is a kinrig clip of one frame (t = 0) naming each hinge by its joint name, in
degrees (robots with ball or slide joints cannot be written that way yet)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "solve",
        help="pose a rig or a robot by IK from a targets file; write Euler angles (a robot: a clip) in degrees",
        description="Solve IK for a rig bundle from the rest pose: move IK handles (joint origins or mesh "
        "vertices) to target positions and write the resulting Euler angles of every joint, in degrees, in the "
        "course's layout (the rest-Euler block of jointRestTransforms.txt). For a robot (ROBOT.xml) from its "
        "posture, written as a one-frame clip of its hinges. Written atomically.",
        epilog=f"{TARGETS_FORMAT}\n\n{ROBOT_FORMAT}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "config",
        nargs="?",
        type=Path,
        help="skin.config, a skinned CHARACTER.glb/.gltf or a robot's ROBOT.xml (default: the bundled character)",
    )
    parser.add_argument("--targets", type=Path, required=True, metavar="FILE", help="targets file (format below)")
    parser.add_argument("-o", "--output", type=Path, help="file to write (default: print to stdout)")
    parser.add_argument("--full", action="store_true", help="write a whole jointRestTransforms.txt")
    parser.add_argument("--method", choices=METHODS, default="dls", help="step rule (default: dls)")
    parser.add_argument("--alpha", type=float, help="Tikhonov damping in radians, (length/rad)^2")
    parser.add_argument("--max-iters", type=int, default=200, help="iterations per sub-step (default: 200)")
    parser.add_argument("--tol", type=float, help="convergence distance, model units (default: 1e-4 x size)")
    parser.add_argument("--max-substep", type=float, help="split target moves into pieces this long")
    parser.add_argument("--posture", type=float, default=0.0, help="posture weight in [0, 1] (default: 0)")
    parser.add_argument(
        "--pin",
        metavar="IDS",
        default="",
        help="comma-separated rig joint ids (a robot: body names) to hold still (their angles stay at rest)",
    )
    parser.add_argument(
        "--orient",
        metavar="IDS",
        default="",
        help="comma-separated handle joint ids (a robot: body names) whose orientation is held too (at rest "
        "unless the line gives one)",
    )
    parser.add_argument(
        "--stiffness-one",
        action="store_true",
        help="stiffness 1 on every joint (the course's step) instead of the bundle's / the default rule",
    )
    add_limits_argument(parser)
    parser.set_defaults(run=run)


#: one target line: (line number, the HANDLE field or None, x y z, its orientation quaternion w x y z or None)
TargetLine = tuple[int, str | None, list[float], np.ndarray | None]


def target_lines(path: Path) -> list[TargetLine]:
    """The lines of a targets file, every one 'x y z' or every one 'HANDLE x y z', each optionally followed by
    an orientation; a malformed line is an InputError with its number."""
    text = read_text(path, "targets file")
    lines: list[TargetLine] = []
    width = None
    for number, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split("#", 1)[0].split()
        if not fields:
            continue
        keyword = next((i for i, f in enumerate(fields) if f in ("quat", "euler")), len(fields))
        fields, turn = fields[:keyword], fields[keyword:]
        if len(fields) not in (3, 4):
            raise InputError(path, f"expected 'x y z' or 'HANDLE x y z', found {len(fields)} fields", number)
        if width is not None and len(fields) != width:
            raise InputError(path, "mixes 'x y z' and 'HANDLE x y z' lines", number)
        width = len(fields)
        try:
            point = [float(v) for v in fields[-3:]]
        except ValueError:
            raise InputError(path, f"coordinates {' '.join(fields[-3:])!r} are not numbers", number) from None
        if not np.isfinite(point).all():
            raise InputError(path, "coordinates must be finite", number)
        lines.append(
            (number, fields[0] if width == 4 else None, point, orientation(path, number, turn) if turn else None)
        )
    if not lines:
        raise InputError(path, "the targets file has no targets")
    return lines


def read_targets(path: Path, rig: Rig) -> tuple[list[Handle], np.ndarray, dict[int, np.ndarray]]:
    """(handles, targets (k, 3), {row: orientation quaternion w x y z}) from a targets file; every defect is
    an InputError with its line."""
    handles: list[Handle] = []
    targets: list[list[float]] = []
    orientations: dict[int, np.ndarray] = {}
    lines = target_lines(path)
    for number, token, point, turn in lines:
        if token is not None:
            handles.append(_handle(path, number, token, rig))
        if turn is not None:
            if token is not None and isinstance(handles[-1], VertexHandle):
                raise InputError(path, "a vertex handle has no orientation", number)
            orientations[len(targets)] = turn
        targets.append(point)
    if lines[0][1] is None:
        if not rig.handles:
            raise InputError(path, "'x y z' lines need the bundle's IKJointIDs, and it has none")
        if len(targets) != len(rig.handles):
            raise InputError(
                path, f"{len(targets)} targets for the bundle's {len(rig.handles)} IK handles {rig.handles}"
            )
        handles = list(rig.handles)
    keys = [(type(h).__name__, h.vertex if isinstance(h, VertexHandle) else h) for h in handles]
    if len(set(keys)) != len(keys):
        raise InputError(path, "a handle is given twice")
    return handles, np.array(targets), orientations


def orientation(path: Path, line: int, fields: list[str]) -> np.ndarray:
    """A unit quaternion (w, x, y, z) from 'quat qw qx qy qz' or 'euler ORDER a b c' (degrees)."""
    kind, values = fields[0], fields[1:]
    if kind == "euler":
        if len(values) != 4 or values[0] not in ROTATE_ORDERS:
            raise InputError(path, f"expected 'euler ORDER a b c' with ORDER one of {', '.join(ROTATE_ORDERS)}", line)
        order, values = values[0], values[1:]
    elif len(values) != 4:
        raise InputError(path, "expected 'quat qw qx qy qz'", line)
    try:
        numbers = np.array([float(v) for v in values])
    except ValueError:
        raise InputError(path, f"orientation {' '.join(values)!r} is not numbers", line) from None
    if not np.isfinite(numbers).all():
        raise InputError(path, "orientation values must be finite", line)
    if kind == "euler":
        return matrix_to_quat(euler_matrix(np.radians(numbers), order))
    norm = float(np.linalg.norm(numbers))
    if norm < 1e-9:
        raise InputError(path, "a quaternion of length 0 is no orientation", line)
    return numbers / norm


def _handle(path: Path, line: int, token: str, rig: Rig) -> Handle:
    if token[:1] in ("v", "V"):
        try:
            vertex = int(token[1:])
        except ValueError:
            raise InputError(path, f"{token!r} is not a vertex handle (v<N>)", line) from None
        if rig.weights is None:
            raise InputError(path, f"vertex handle {token} needs skin weights, and the bundle has none", line)
        if not 0 <= vertex < rig.vertices.shape[0]:
            raise InputError(path, f"vertex {vertex} is out of range 0..{rig.vertices.shape[0] - 1}", line)
        return VertexHandle.from_rig(rig, vertex)
    try:
        joint = int(token)
    except ValueError:
        raise InputError(path, f"handle {token!r} is neither a joint id nor v<N>", line) from None
    if not 0 <= joint < rig.num_joints:
        raise InputError(path, f"joint {joint} is out of range 0..{rig.num_joints - 1}", line)
    return joint


def format_euler(euler_deg: np.ndarray) -> str:
    """The rest-Euler block: x y z of every joint, in degrees, on one line."""
    return " ".join(repr(float(v)) for v in euler_deg.ravel()) + "\n"


def format_rest_transforms(rig: Rig, euler_deg: np.ndarray) -> str:
    """A whole jointRestTransforms.txt: translations, the new Euler block, orients, rotate orders."""
    blocks = [rig.rest_translations, euler_deg, rig.joint_orients_deg]
    lines = [" ".join(repr(float(v)) for v in block.ravel()) for block in blocks]
    return "\n".join([*lines, " ".join(rig.rotate_orders)]) + "\n"


def joint_ids(text: str, rig: Rig, option: str) -> list[int]:
    """Comma-separated rig joint ids from a command-line option; a bad one is a KinrigError naming it."""
    ids = []
    for part in text.replace(",", " ").split():
        try:
            joint = int(part)
        except ValueError:
            raise KinrigError(f"{option}: {part!r} is not a joint id") from None
        if not 0 <= joint < rig.num_joints:
            raise KinrigError(f"{option}: joint {joint} is out of range 0..{rig.num_joints - 1}")
        ids.append(joint)
    return ids


def run(args: argparse.Namespace) -> int:
    if args.config is not None and args.config.suffix.lower() == ".xml":
        from kinrig.commands.solve_robot import run_robot

        return run_robot(args)
    rig = load_rig(args.config or default_bundle(), args.limits)
    pinned = joint_ids(args.pin, rig, "--pin")
    marked = set(joint_ids(args.orient, rig, "--orient")) | set(rig.orient)
    handles, targets, orientations = read_targets(args.targets, rig)
    oriented = [r for r, h in enumerate(handles) if r in orientations or (isinstance(h, int) and h in marked)]
    model = build_model(rig, mesh=False)  # vertex handles take their rest positions from the rig
    size = rig.size()
    try:
        solver = IKSolver(
            model,
            handles,
            method=args.method,
            alpha=args.alpha if args.alpha is not None else 1e-5 * size**2,
            max_iters=args.max_iters,
            tol=args.tol if args.tol is not None else 1e-4 * size,
            max_substep=args.max_substep,
            posture_weight=args.posture,
            stiffness=1.0 if args.stiffness_one else None,
            pinned=pinned,
            orientation_weights=[1.0 if r in oriented else 0.0 for r in range(len(handles))],
        )
    except ValueError as err:
        raise KinrigError(str(err)) from None
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    quats = solver.rest_orientations.copy()
    for row, quat in orientations.items():
        quats[row] = quat
    result = solver.solve(data, targets, quats)
    euler = np.degrees(solver.rig_index.euler(data.qpos))
    text = format_rest_transforms(rig, euler) if args.full else format_euler(euler)
    if args.output:
        write_text_atomic(args.output, text)
    else:
        sys.stdout.write(text)
    state = "converged" if result.converged else "did NOT converge (wrote the closest pose found)"
    print(
        f"kinrig solve: {state} in {result.iterations} iterations; handle errors "
        + " ".join(f"{e:.3g}" for e in result.errors)
        + (
            "; orientation errors (rad) " + " ".join(f"{result.orientation_errors[r]:.3g}" for r in oriented)
            if oriented
            else ""
        )
        + (f"; wrote {args.output}" if args.output else ""),
        file=sys.stderr,
    )
    return 0 if result.converged else 1
