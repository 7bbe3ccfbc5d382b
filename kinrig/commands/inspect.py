"""``kinrig inspect``: what kinrig reads from a robot model (MJCF) or a rig bundle, and the handles it finds."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from kinrig.core.mjcf import build_model
from kinrig.core.naming import RigIndex
from kinrig.io.bundle import load_bundle
from kinrig.io.gltf_import import find_gltf_handles, read_skin
from kinrig.io.paths import default_bundle
from kinrig.io.rigs import is_gltf
from kinrig.io.robot import Robot, describe, load_robot
from kinrig.io.robot_handles import Found, Missing, find_handles

EPILOG = """\
handles: the head, the hands and the feet, found by body names (hand/wrist, else the forearm or elbow link
that ends an arm; foot/ankle/ank_roll, else a toe; head/head_tilt; sides from l_/left_/_R ... or, for a
name without one, from where the body is: +y of the root is left), else by the skeleton's shape (the ends of
the two longest chains are the feet, of the next two the hands, the highest end above them the head). Each
line says which rule found it; a part not found says so. See docs/robots.md."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "inspect",
        help="show a robot model's or a character's joints, posture and the handles kinrig finds",
        description="Read a MuJoCo robot model (MJCF, as it is), a skinned glTF character (.glb/.gltf: its "
        "skin's joints as kinrig's rig) or a CS520 rig bundle (skin.config or its "
        "folder; default: the bundled character) and print what kinrig takes from it: the bodies, the root (free "
        "or fixed), the movable joints with their ranges, the keyframe used as the rest posture, the actuators, "
        "and the handles (end effectors) with the rule that found each. Nothing is written.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "model", nargs="?", type=Path, help="ROBOT.xml, CHARACTER.glb/.gltf, or skin.config / its folder"
    )
    parser.add_argument(
        "--handles",
        metavar="BODY,BODY",
        help="use these bodies (joints of a glTF) as the handles instead of finding them (MJCF and glTF)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    path: Path = args.model or default_bundle()
    given = [name.strip() for name in args.handles.split(",") if name.strip()] if args.handles else None
    if path.suffix.lower() == ".xml":
        robot = load_robot(path)
        found, missing = find_handles(robot, given)
    elif is_gltf(path):
        robot, found, missing = find_gltf_handles(path, read_skin(path).rig, given)
    else:
        robot, found = _bundle(path)
        missing = []
    print("\n".join(summary(robot, found, missing)))
    return 0


def _bundle(path: Path) -> tuple[Robot, list[Found]]:
    """A rig bundle as the model kinrig builds of it, and its handles from ``skin.config`` (IKJointIDs)."""
    rig = load_bundle(path)
    model = build_model(rig, mesh=False)
    index = RigIndex.from_model(model)
    config = path / "skin.config" if path.is_dir() else path
    found = [
        Found(
            f"handle {k}",
            index.names[j],
            "skin.config",
            f"IKJointIDs entry {k}: joint {j}" + (f" ({rig.names[j]})" if rig.names else ""),
        )
        for k, j in enumerate(rig.handles)
    ]
    return describe(config, model), found


def _range(kind: str, limits: tuple[float, float] | None) -> str:
    if limits is None:
        return "no range"
    if kind == "slide":
        return f"[{limits[0]:.4g}, {limits[1]:.4g}]"
    return f"[{math.degrees(limits[0]):.1f}, {math.degrees(limits[1]):.1f}] deg"


def summary(robot: Robot, found: list[Found], missing: list[Missing]) -> list[str]:
    """The lines ``kinrig inspect`` prints."""
    model = robot.model
    names = robot.body_names
    root = names[robot.root_body]
    if robot.root_joint is not None:
        root_text = f"free joint '{robot.root_joint}' on '{root}'" if robot.root_joint else f"free joint on '{root}'"
    else:
        root_text = f"fixed base '{root}'"
    limited = sum(joint.range is not None for joint in robot.joints)
    lines = [
        f"model: {robot.path}",
        f"root: {root_text}",
        f"posture: {robot.posture_name}",
        f"bodies ({model.nbody - 1}):",
    ]
    lines += [f"  {names[b]}  (parent {names[model.body_parentid[b]]})" for b in range(1, model.nbody)]
    kinds = ", ".join(
        f"{sum(j.kind == k for j in robot.joints)} {k}"
        for k in ("hinge", "ball", "slide")
        if any(j.kind == k for j in robot.joints)
    )
    lines.append(f"movable joints ({len(robot.joints)}: {kinds}; {limited} with a range):")
    for joint in robot.joints:
        axis = " ".join(f"{a:g}" for a in joint.axis) if joint.kind != "ball" else "-"
        lines.append(f"  {joint.name}  {joint.kind}  axis {axis}  on {joint.body}  {_range(joint.kind, joint.range)}")
    lines.append(f"actuators ({len(robot.actuators)}):")
    lines += [f"  {name} -> {target}" for name, target in robot.actuators]
    lines.append(f"handles ({len(found)}):")
    lines += [f"  {hit.role}: {hit.body}  [{hit.rule}] {hit.why}" for hit in found]
    lines += [f"  {miss.role}: not found ({miss.why})" for miss in missing]
    return lines
