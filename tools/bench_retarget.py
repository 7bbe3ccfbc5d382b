#!/usr/bin/env python3
"""Retargeting benchmark: the CMU walk (524 frames at 120 fps) onto the critter and the course armadillo,
kinrig's ``retarget`` against mink solving the same per-frame targets, in the same run.

kinrig: the whole :func:`kinrig.retarget.retarget` (BVH forward kinematics of every frame, mapping,
alignment, IK of every frame warm-started, the quality report), fastest of ``--repeat`` runs; frames per
second = frames / that time. mink: one position-only ``FrameTask`` per handle site, ``solve_ik`` with daqp
(its default configuration limits: the model's joint ranges), dt = 1, on exactly the targets kinrig's IK
solved (the capture's facing taken out), warm-started from the previous frame's pose, iterated each frame
until every handle is within the same tolerance or the same iteration cap; only this loop is timed, fastest
of ``--repeat`` runs too (fewer where they pass 2 s: the critter's mink run takes ~3 s), so that a busy
machine slows both sides' best alike.

``--json`` prints ``{"critter": {"frames_per_s", "mink_frames_per_s", "speedup_vs_mink", "ik_frames_per_s",
"ik_speedup_vs_mink"}, "armadillo": {…}}``: the last two time kinrig's per-frame IK loop alone on the same
targets, like for like with mink's loop.
Without it, a table with each solver's tracking error, and ``--limbs`` adds the elbow/knee handle
measurement (critter: limb handle weight 0, 0.1, 0.3).
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kinrig.core.naming import RigIndex  # noqa: E402
from kinrig.core.pose import rest_qpos  # noqa: E402
from kinrig.core.rig import Rig  # noqa: E402
from kinrig.io.bundle import load_bundle  # noqa: E402
from kinrig.io.bvh import Motion, read_bvh  # noqa: E402
from kinrig.io.paths import default_bundle, find_course_data  # noqa: E402
from kinrig.retarget import Retargeted, ik_model, retarget  # noqa: E402
from kinrig.retarget.mapping import parse_map  # noqa: E402
from kinrig.retarget.solve import MAX_ITERS, TOL_SCALE, solve_frames  # noqa: E402

COURSE = find_course_data()
#: the shared motion folder sits beside the course's bundles (``…/data/motion``)
WALK = (COURSE.parent if COURSE else ROOT.parent / "shared" / "data") / "motion" / "cmu_12_01_walk.bvh"
ARMADILLO_MAP = "15=LeftHand,19=RightHand,4=LeftFoot,8=RightFoot"
MINK_DAMPING = 1e-4  # as in tools/bench_ik.py
MINK_BUDGET = 2.0  # seconds of mink runs per character, at most (at least one run)


def characters() -> list[tuple[str, Rig, str | None]]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out: list[tuple[str, Rig, str | None]] = [("critter", load_bundle(default_bundle()), None)]
        armadillo = COURSE / "armadillo" / "skin.config" if COURSE else None
        if armadillo is not None and armadillo.exists():
            out.append(("armadillo", load_bundle(armadillo), ARMADILLO_MAP))
    return out


def time_kinrig(
    rig: Rig, motion: Motion, model: mujoco.MjModel, mapping: str | None, repeat: int
) -> tuple[float, Retargeted]:
    handles = parse_map(mapping, rig, motion)
    best, result = np.inf, None
    gc.disable()
    try:
        for _ in range(repeat):
            start = time.perf_counter()
            result = retarget(rig, motion, mapping=handles, model=model)
            best = min(best, time.perf_counter() - start)
    finally:
        gc.enable()
    assert result is not None
    return best, result


def ik_targets(result: Retargeted, rig: Rig) -> np.ndarray:
    """The targets kinrig's IK solved: the world targets with the capture's facing H(t) taken out."""
    centre = rig.rest_joint_positions()[rig.root]
    turns = result.alignment.turns()
    return centre + np.einsum("fji,fkj->fki", turns, result.targets - centre)


def time_kinrig_ik(model: mujoco.MjModel, result: Retargeted, targets: np.ndarray, tol: float, repeat: int) -> float:
    """Seconds of kinrig's per-frame IK loop alone (:func:`kinrig.retarget.solve.solve_frames`) on ``targets``,
    fastest of ``repeat``: the like-for-like figure beside mink's loop."""
    best = np.inf
    gc.disable()
    try:
        for _ in range(repeat):
            start = time.perf_counter()
            solve_frames(model, result.handles.joints, result.handles.weights, targets, tol=tol)
            best = min(best, time.perf_counter() - start)
    finally:
        gc.enable()
    return float(best)


def time_mink(
    model: mujoco.MjModel, joints: list[int], targets: np.ndarray, tol: float, repeat: int
) -> tuple[float, np.ndarray]:
    """(seconds, handle errors (F, k)) of mink following ``targets`` frame by frame, warm-started: the fastest of
    ``repeat`` runs, fewer once MINK_BUDGET seconds are spent (the critter's run alone takes ~3 s)."""
    best, errors, spent = np.inf, np.empty(0), 0.0
    for _ in range(repeat):
        seconds, errors = _mink_run(model, joints, targets, tol)
        best, spent = min(best, seconds), spent + seconds
        if spent > MINK_BUDGET:
            break
    return float(best), errors


def _mink_run(model: mujoco.MjModel, joints: list[int], targets: np.ndarray, tol: float) -> tuple[float, np.ndarray]:
    import mink

    index = RigIndex.from_model(model)
    sites = index.site[joints]
    configuration = mink.Configuration(model)
    configuration.update(rest_qpos(model))
    tasks = [mink.FrameTask(model.site(s).name, "site", position_cost=1.0, orientation_cost=0.0) for s in sites]
    tol2 = tol * tol
    errors = np.empty(targets.shape[:2])
    gc.disable()
    start = time.perf_counter()
    try:
        for f, goal in enumerate(targets):
            for task, point in zip(tasks, goal, strict=True):
                task.set_target(mink.SE3.from_translation(point))
            for iteration in range(MAX_ITERS + 1):
                error = goal - configuration.data.site_xpos[sites]
                if ((error * error).sum(axis=1) <= tol2).all() or iteration == MAX_ITERS:
                    break
                velocity = mink.solve_ik(configuration, tasks, 1.0, "daqp", damping=MINK_DAMPING)
                configuration.integrate_inplace(velocity, 1.0)
            errors[f] = np.linalg.norm(goal - configuration.data.site_xpos[sites], axis=1)
    finally:
        seconds = time.perf_counter() - start
        gc.enable()
    return seconds, errors


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py retarget", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the summary object")
    parser.add_argument("--repeat", type=int, default=3, help="runs per character and solver; the fastest is kept")
    parser.add_argument("--no-mink", action="store_true", help="skip the mink peer")
    parser.add_argument("--limbs", action="store_true", help="also measure elbow/knee handles on the critter")
    parser.add_argument("--bvh", type=Path, default=WALK)
    args = parser.parse_args(argv)

    motion = read_bvh(args.bvh)
    summary: dict[str, dict[str, Any]] = {}
    rows = []
    for name, rig, mapping in characters():
        model = ik_model(rig)
        seconds, result = time_kinrig(rig, motion, model, mapping, args.repeat)
        frames = result.quality.frames
        entry: dict[str, Any] = {"frames_per_s": round(frames / seconds, 1)}
        size = rig.size()
        rows.append((name, "kinrig", frames / seconds, np.median(result.errors) / size, result.errors.max() / size))
        targets = ik_targets(result, rig)
        ik_seconds = time_kinrig_ik(model, result, targets, TOL_SCALE * size, args.repeat)
        entry["ik_frames_per_s"] = round(frames / ik_seconds, 1)
        if not args.no_mink:
            try:
                mink_seconds, mink_errors = time_mink(
                    model, result.handles.joints, targets, TOL_SCALE * size, args.repeat
                )
            except ImportError:
                mink_seconds = None
            if mink_seconds is not None:
                entry["mink_frames_per_s"] = round(frames / mink_seconds, 1)
                entry["speedup_vs_mink"] = round(mink_seconds / seconds, 1)
                entry["ik_speedup_vs_mink"] = round(mink_seconds / ik_seconds, 1)
                rows.append(
                    (name, "mink", frames / mink_seconds, np.median(mink_errors) / size, mink_errors.max() / size)
                )
        summary[name] = entry
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{motion.path.name}: {motion.num_frames} frames at {motion.fps:g} fps; errors as % of the character's size")
    print(f"{'character':<10} {'solver':<7} {'frames/s':>9} {'median %':>9} {'max %':>7}")
    for name, solver, rate, median, largest in rows:
        print(f"{name:<10} {solver:<7} {rate:>9.0f} {100 * median:>9.4f} {100 * largest:>7.2f}")
    for name, entry in summary.items():
        if "speedup_vs_mink" in entry:
            print(
                f"{name}: whole retarget {entry['speedup_vs_mink']:.1f}x mink's IK loop; kinrig's IK loop alone "
                f"{entry['ik_frames_per_s']:.0f} frames/s, {entry['ik_speedup_vs_mink']:.1f}x"
            )
    if args.limbs:
        rig = characters()[0][1]
        model = ik_model(rig)
        print("\nelbow/knee handles on the critter (the hands, feet and head are the first 5 handles):")
        print(f"{'limb weight':>11} {'median %':>9} {'max %':>7} {'not conv.':>9} {'change deg':>10} {'frames/s':>9}")
        for weight in (0.0, 0.1, 0.3):
            start = time.perf_counter()
            result = retarget(rig, motion, limb_weight=weight, model=model)
            rate = result.quality.frames / (time.perf_counter() - start)
            q = result.quality
            print(
                f"{weight:>11g} {100 * q.median[:5].max():>9.4f} {100 * q.max[:5].max():>7.2f} {q.not_converged:>9} "
                f"{q.max_change_smooth_deg:>10.1f} {rate:>9.0f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
