"""``kinrig solve ROBOT.xml``: the scripted posing of :mod:`kinrig.commands.solve` on a robot MJCF.

The robot is loaded with kinrig's sites and targets (:func:`kinrig.io.robot_rig.load_robot_rig`; the file is
not edited). Handles are named by body: 'x y z' lines take the handles found (``kinrig inspect`` lists them, in
that order), 'BODY x y z' lines make those bodies the handles. The IK starts from the robot's posture; a free
root is held there (pinned), so the written clip — one frame, each hinge by its own joint name, in degrees
(:mod:`kinrig.io.clip`) — is the whole pose. ``--pin`` and ``--orient`` take body names.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from kinrig.commands.solve import target_lines
from kinrig.core.errors import InputError, KinrigError
from kinrig.ik import IKSolver
from kinrig.io.clip import clip_from_poses
from kinrig.io.robot_rig import RobotRig, load_robot_rig


def body_names(text: str, rig: RobotRig, option: str) -> list[int]:
    """Comma-separated body names from ``option`` → joint ids of the rig's index; KinrigError naming a bad one."""
    joints = []
    for name in text.replace(",", " ").split():
        try:
            joints.append(rig.index.joint_of(name))
        except ValueError as err:
            raise KinrigError(f"{option}: {err}") from None
    return joints


def run_robot(args: argparse.Namespace) -> int:
    if args.full:
        raise KinrigError("--full: a robot's pose is written as a clip, not as a jointRestTransforms.txt")
    lines = target_lines(args.targets)
    named = [token for _, token, _, _ in lines if token is not None]
    rig = load_robot_rig(args.config)
    if named:
        bodies = set(rig.robot.body_names)
        for number, token, _, _ in lines:
            if token not in bodies:
                raise InputError(args.targets, f"no body {token!r} in {args.config}", number)
        if len(set(named)) != len(named):
            raise InputError(args.targets, "a handle is given twice")
        rig = load_robot_rig(args.config, handles=named)
    elif len(lines) != len(rig.found):
        found = ", ".join(f"{hit.role} {hit.body}" for hit in rig.found)
        raise InputError(args.targets, f"{len(lines)} targets for the robot's {len(rig.found)} handles ({found})")
    model = rig.model
    odd = [j for j in rig.robot.joints if j.kind != "hinge" or not model.joint(j.id).name]
    if odd:
        what = (
            f"{odd[0].kind} joint {odd[0].name!r}" if odd[0].kind != "hinge" else f"an unnamed hinge on {odd[0].body}"
        )
        raise KinrigError(f"{args.config}: {what}: a clip holds named hinges only")
    pinned = body_names(args.pin, rig, "--pin") + ([rig.index.root] if rig.index.root >= 0 else [])
    marked = set(body_names(args.orient, rig, "--orient"))
    oriented = [r for r, (_, _, _, turn) in enumerate(lines) if turn is not None or rig.index.handles[r] in marked]
    try:
        solver = IKSolver(
            model,
            rig.index.handles,
            method=args.method,
            alpha=args.alpha,
            max_iters=args.max_iters,
            tol=args.tol,
            max_substep=args.max_substep,
            posture_weight=args.posture,
            stiffness=1.0 if args.stiffness_one else None,
            pinned=pinned,
            orientation_weights=[1.0 if r in oriented else 0.0 for r in range(len(lines))],
        )
    except ValueError as err:
        raise KinrigError(str(err)) from None
    data = solver.new_data()
    quats = solver.rest_orientations.copy()
    for row, (_, _, _, turn) in enumerate(lines):
        if turn is not None:
            quats[row] = turn
    result = solver.solve(data, np.array([point for _, _, point, _ in lines]), quats)
    clip = clip_from_poses(
        model,
        [0.0],
        data.qpos[None],
        dofs=[joint.name for joint in rig.robot.joints],
        character=args.config,
        metadata=["made by: kinrig solve", *(f"handle: {hit.role} {hit.body}" for hit in rig.found)],
    )
    if args.output:
        clip.write(args.output)
    else:
        sys.stdout.write(clip.text())
    state = "converged" if result.converged else "did NOT converge (wrote the closest pose found)"
    print(
        f"kinrig solve: {state} in {result.iterations} iterations; handle errors "
        + " ".join(f"{hit.body} {e:.3g}" for hit, e in zip(rig.found, result.errors, strict=True))
        + (f"; wrote {args.output}" if args.output else ""),
        file=sys.stderr,
    )
    return 0 if result.converged else 1
