"""Retargeting: the CMU walk (524 frames at 120 fps) onto the critter, the course armadillo and the shared glTF
CesiumMan (its handles found by name, as ``kinrig retarget`` finds them), kinrig's ``retarget`` against mink
solving the same per-frame targets, in the same run.

kinrig: the whole :func:`kinrig.retarget.retarget` (BVH forward kinematics of every frame, mapping,
alignment, IK of every frame warm-started, the quality report), fastest of ``--repeat`` runs; frames per
second = frames / that time. mink (:mod:`bench.peers`, position-only, the model's joint ranges): on exactly
the targets kinrig's IK solved (the capture's facing taken out), warm-started from the previous frame's pose,
iterated each frame until every handle is within the same tolerance or the same iteration cap; only this
loop is timed, fastest of ``--repeat`` runs too (fewer once they pass :data:`MINK_BUDGET_S`), so that a busy
machine slows both sides' best alike.

``--json`` prints ``{"critter": {"frames_per_s", "mink_frames_per_s", "speedup_vs_mink", "ik_frames_per_s",
"ik_speedup_vs_mink", "dataset": {"clips", "jobs", "frames_per_s", "frames_per_s_one_job"}}, "armadillo": {…},
"CesiumMan": {…}, "op3": {…}, "toddlerbot": {…}}``: the IK figures time kinrig's per-frame IK loop alone on the
same targets, like for like with mink's loop; ``"quality"``: ``{"skate_ratio", "float_leg",
"penetration_leg", "limit_excess_deg", "jitter_ratio"}`` of kinrig's result (contacts on:
:mod:`kinrig.retarget.artifacts`; goals ≤ 0.25, ≤ 0.01, ≤ 0.005, 0, ≤ 1.2); ``dataset`` (:func:`dataset`; the
critter only: the armadillo's ``--map`` names the CMU walk's joints, which the other captures' dialects name
otherwise) every shared capture at ``--jobs`` workers and at one.

Robots (``--robots``, default op3 and toddlerbot from ``../shared/data/robots``, skipped when absent): the whole
:func:`kinrig.retarget.robot.retarget_robot` on the robot loaded for IK once (loading is not timed), its IK
holding the free root; mink on the same per-frame targets with the same handle points, on the robot compiled
from the same file with its free joint removed and the root body placed at the posture (a fixed base: the
same DOFs kinrig's IK moves). Without it, a table with each solver's tracking error, and
``--limbs`` adds the elbow/knee handle measurement (critter: limb handle weight 0, 0.1, 0.3).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bench import characters, gltf
from bench.figures import Table, cell, pick, ratio
from bench.peers import MinkPeer
from bench.timing import repeat
from kinrig.core.naming import RigIndex
from kinrig.core.pose import rest_qpos
from kinrig.core.rig import Rig
from kinrig.io.bvh import read_bvh
from kinrig.io.paths import default_bundle, find_course_data
from kinrig.io.rigs import load_rig
from kinrig.io.robot import delete_element
from kinrig.io.robot_rig import RobotRig, load_robot_rig
from kinrig.retarget import Retargeted, ik_model, retarget
from kinrig.retarget.mapping import parse_map
from kinrig.retarget.robot import retarget_robot, robot_skeleton
from kinrig.retarget.solve import MAX_ITERS, TOL_SCALE, solve_frames

#: the shared motion folder sits beside the course's bundles (``…/data/motion``)
MOTION = (find_course_data() or characters.ROOT.parent / "shared" / "data" / "cs520").parent / "motion"
WALK = MOTION / "cmu_12_01_walk.bvh"
ARMADILLO_MAP = "15=LeftHand,19=RightHand,4=LeftFoot,8=RightFoot"
MINK_BUDGET_S = 2.0  # seconds of mink runs per character, at most (at least one run)
#: the artifact metrics of kinrig's result in ``"quality"`` (kinrig.retarget.artifacts)
QUALITY = ("skate_ratio", "float_leg", "penetration_leg", "limit_excess_deg", "jitter_ratio")
ROBOTS = "op3,toddlerbot"


def cast() -> list[tuple[str, Rig, str | None]]:
    """(name, rig, mapping): the critter with its named joints, the armadillo (when here) with ARMADILLO_MAP,
    CesiumMan (when here) with the handles found on it."""
    out: list[tuple[str, Rig, str | None]] = [("critter", characters.rig("critter"), None)]
    if characters.course_has("armadillo"):
        out.append(("armadillo", characters.rig("armadillo"), ARMADILLO_MAP))
    cesium = gltf.FOLDER / gltf.CHARACTERS["CesiumMan"]
    if cesium.exists():
        out.append(("CesiumMan", load_rig(cesium), None))
    return out


def ik_targets(result: Retargeted, rig: Rig | None = None) -> np.ndarray:
    """The targets kinrig's IK solved: the world targets with the capture's facing H(t) taken out about the
    root at rest (``rig``'s, else the result's origin)."""
    centre = result.origin if rig is None else rig.rest_joint_positions()[rig.root]
    turns = result.alignment.turns()
    return centre + np.einsum("fji,fkj->fki", turns, result.targets - centre)


def mink_follow(peer: MinkPeer, rest: np.ndarray, targets: np.ndarray, tol: float) -> np.ndarray:
    """mink following ``targets`` frame by frame from rest, warm-started: the handle errors (F, k)."""
    peer.start(rest)
    errors = np.empty(targets.shape[:2])
    for f, goal in enumerate(targets):
        peer.follow(goal, tol, MAX_ITERS)
        errors[f] = peer.errors(goal)
    return errors


def measure(name: str, rig: Rig, mapping: str | None, motion: Any, args: argparse.Namespace) -> tuple[dict, list]:
    """The character's --json entry, and its rows of (solver, frames/s, median error, max error) / size."""
    model = ik_model(rig)
    handles = parse_map(mapping, rig, motion)
    whole = repeat(lambda: retarget(rig, motion, mapping=handles, model=model), args.repeat)
    result, size = whole.result, rig.size()
    frames, tol = result.quality.frames, TOL_SCALE * size
    entry: dict[str, Any] = {"frames_per_s": round(frames / whole.best, 1)}
    metrics = result.metrics()
    entry["quality"] = {key: round(metrics[key], 5) for key in QUALITY}
    rows = [("kinrig", frames / whole.best, np.median(result.errors) / size, result.errors.max() / size)]
    targets = ik_targets(result, rig)
    joints, weights = result.handles.joints, result.handles.weights
    ik_loop = repeat(lambda: solve_frames(model, joints, weights, targets, tol=tol), args.repeat)
    entry["ik_frames_per_s"] = round(frames / ik_loop.best, 1)
    if not args.no_mink:
        try:
            peer = MinkPeer(model, RigIndex.from_model(model).site[joints])
        except ImportError:
            return entry, rows
        rest = rest_qpos(model)
        mink = repeat(lambda: mink_follow(peer, rest, targets, tol), args.repeat, budget_s=MINK_BUDGET_S)
        entry["mink_frames_per_s"] = round(frames / mink.best, 1)
        entry["speedup_vs_mink"] = round(mink.best / whole.best, 1)
        entry["ik_speedup_vs_mink"] = round(mink.best / ik_loop.best, 1)
        rows.append(("mink", frames / mink.best, np.median(mink.result) / size, mink.result.max() / size))
    return entry, [(name, *row) for row in rows]


def fixed_base(rig: RobotRig, bodies: list[int]) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    """(model, sites, rest qpos): the robot's file compiled with its free joint removed and the root body at the
    posture, a site at the origin of each of ``bodies`` (the handles), the posture of the remaining joints."""
    robot = rig.robot
    spec = mujoco.MjSpec.from_file(str(robot.path))
    posed = robot.posed()
    root = spec.body(robot.body_names[robot.root_body])
    for joint in list(root.joints):
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            delete_element(spec, joint)
    root.pos = posed.xpos[robot.root_body].tolist()
    root.quat = posed.xquat[robot.root_body].tolist()
    for k, body in enumerate(bodies):
        spec.body(robot.body_names[body]).add_site(name=f"bench_handle_{k}")
    for key in list(spec.keys):  # their qpos has the free joint's 7 numbers
        delete_element(spec, key)
    model = spec.compile()
    sites = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"bench_handle_{k}") for k in range(len(bodies))]
    )
    rest = np.empty(model.nq)
    for j in range(model.njnt):
        own = robot.model.joint(model.joint(j).name)
        count = {int(mujoco.mjtJoint.mjJNT_BALL): 4}.get(int(model.jnt_type[j]), 1)
        start, source = model.jnt_qposadr[j], own.qposadr[0]
        rest[start : start + count] = robot.posture[source : source + count]
    return model, sites, rest


def measure_robot(name: str, path: Path, motion: Any, args: argparse.Namespace) -> tuple[dict, list]:
    """The robot's --json entry (module docstring), and its rows as :func:`measure` makes them."""
    rig = load_robot_rig(path, shapes=False)  # as kinrig retarget loads it
    whole = repeat(lambda: retarget_robot(rig, motion), args.repeat)
    result = whole.result
    frames = result.quality.frames
    skeleton = robot_skeleton(rig.robot, rig.found, rig.model)
    tol = TOL_SCALE * skeleton.size
    entry: dict[str, Any] = {"frames_per_s": round(frames / whole.best, 1)}
    metrics = result.metrics()
    entry["quality"] = {key: round(metrics[key], 5) for key in QUALITY}
    size = skeleton.size
    rows = [(name, "kinrig", frames / whole.best, np.median(result.errors) / size, result.errors.max() / size)]
    targets = ik_targets(result)
    joints = [rig.index.names.index(skeleton.names[b]) for b in result.handles.joints]
    weights = result.handles.weights
    pinned = [rig.index.root] if rig.index.root >= 0 else []
    ik_loop = repeat(lambda: solve_frames(rig.model, joints, weights, targets, tol=tol, pinned=pinned), args.repeat)
    entry["ik_frames_per_s"] = round(frames / ik_loop.best, 1)
    if not args.no_mink:
        model, sites, rest = fixed_base(rig, result.handles.joints)
        try:
            peer = MinkPeer(model, sites)
        except ImportError:
            return entry, rows
        mink = repeat(lambda: mink_follow(peer, rest, targets, tol), args.repeat, budget_s=MINK_BUDGET_S)
        entry["mink_frames_per_s"] = round(frames / mink.best, 1)
        entry["speedup_vs_mink"] = round(mink.best / whole.best, 1)
        entry["ik_speedup_vs_mink"] = round(mink.best / ik_loop.best, 1)
        rows.append((name, "mink", frames / mink.best, np.median(mink.result) / size, mink.result.max() / size))
    return entry, rows


def dataset(config: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The rig's ``"dataset"`` entry: every shared capture (all of MOTION, subfolders too) retargeted as
    ``kinrig retarget MOTION -o OUTDIR`` does it (:mod:`kinrig.retarget.dataset`: read, retarget, write each
    clip, its summary row), in one process and in ``--jobs`` workers; frames written per second of wall time,
    the fastest of ``--repeat`` rounds, each round one run of each, in turn (a burst of load from elsewhere
    hits both). The workers are started (and have loaded the rig) before the timing: that start is paid once
    per dataset, not per clip."""
    from kinrig.retarget import dataset as ds

    options = ds.Options(config)
    single, parallel = math.inf, math.inf
    with tempfile.TemporaryDirectory() as folder, ds.worker_pool(options, args.jobs) as pool:
        jobs = ds.find_motions([str(MOTION)], Path(folder))
        worker = ds.Worker(options)  # loaded before the timing, as the pool's are
        list(pool.map(time.sleep, [0.5] * args.jobs))  # every worker started
        ds.run(jobs[-1:] * args.jobs, options, args.jobs, force=True, pool=pool)  # and has loaded the rig
        for _ in range(max(args.repeat, 1)):
            one = repeat(lambda: [worker.job(job) for job in jobs], 1)  # what run() does with one job
            many = repeat(lambda: ds.run(jobs, options, args.jobs, force=True, pool=pool), 1)
            single, parallel = min(single, one.best), min(parallel, many.best)
    total = _frames(one.result)
    assert _frames(many.result) == total
    return {
        "clips": len(jobs),
        "jobs": args.jobs,
        "frames_per_s": round(total / parallel, 1),
        "frames_per_s_one_job": round(total / single, 1),
    }


def has_datasets() -> bool:
    """Whether the kinrig measured has :mod:`kinrig.retarget.dataset` (``compare`` may run an older one)."""
    return importlib.util.find_spec("kinrig.retarget.dataset") is not None


def _frames(outcomes: list[Any]) -> int:
    """The frames written by a dataset run (AssertionError if a capture failed)."""
    failed = [o.error for o in outcomes if o.status != "ok"]
    assert not failed, failed
    return sum(int(o.row["frames"]) for o in outcomes)


def limbs(motion: Any) -> None:
    """Elbow/knee handles on the critter: tracking and smoothness for limb weights 0, 0.1, 0.3."""
    rig = characters.rig("critter")
    model: mujoco.MjModel = ik_model(rig)
    print("\nelbow/knee handles on the critter (the hands, feet and head are the first 5 handles):")
    print(f"{'limb weight':>11} {'median %':>9} {'max %':>7} {'not conv.':>9} {'change deg':>10} {'frames/s':>9}")
    for weight in (0.0, 0.1, 0.3):
        start = time.perf_counter()
        q = retarget(rig, motion, limb_weight=weight, model=model).quality
        rate = q.frames / (time.perf_counter() - start)
        print(
            f"{weight:>11g} {100 * q.median[:5].max():>9.4f} {100 * q.max[:5].max():>7.2f} {q.not_converged:>9} "
            f"{q.max_change_smooth_deg:>10.1f} {rate:>9.0f}"
        )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py retarget", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the summary object")
    parser.add_argument("--repeat", type=int, default=3, help="runs per character and solver; the fastest is kept")
    parser.add_argument("--no-mink", action="store_true", help="skip the mink peer")
    parser.add_argument("--limbs", action="store_true", help="also measure elbow/knee handles on the critter")
    parser.add_argument("--bvh", type=Path, default=WALK)
    parser.add_argument("--robots", default=ROBOTS, help=f"shared robots, '' for none ({ROBOTS})")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes of the dataset measurement")
    parser.add_argument("--no-dataset", action="store_true", help="skip the dataset measurement")
    args = parser.parse_args(argv)
    motion = read_bvh(args.bvh)
    summary: dict[str, dict[str, Any]] = {}
    rows = []
    for name, rig, mapping in cast():
        summary[name], character_rows = measure(name, rig, mapping, motion, args)
        rows += character_rows
        if name == "critter" and not args.no_dataset and MOTION.is_dir() and has_datasets():
            summary[name]["dataset"] = dataset(default_bundle(), args)
    for name in filter(None, args.robots.split(",")):
        path = characters.robot_path(name)
        if path is not None:
            summary[name], robot_rows = measure_robot(name, path, motion, args)
            rows += robot_rows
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
    for name, entry in summary.items():
        if "dataset" in entry:
            d = entry["dataset"]
            print(
                f"{name}: the {d['clips']} shared captures as a dataset: {d['frames_per_s']:.0f} frames/s with "
                f"{d['jobs']} jobs, {d['frames_per_s_one_job']:.0f} with one "
                f"({d['frames_per_s'] / d['frames_per_s_one_job']:.2f}x)"
            )
    if args.limbs:
        limbs(motion)
    return 0


def table(result: dict[str, Any]) -> Table:
    rows = [
        [
            name,
            cell(e["frames_per_s"], 0),
            cell(e["ik_frames_per_s"], 0),
            cell(e.get("mink_frames_per_s"), 0),
            ratio(e.get("speedup_vs_mink")),
            ratio(e.get("ik_speedup_vs_mink")),
        ]
        for name, e in result.items()
    ]
    return Table(
        ["character", "retarget frames/s", "IK loop frames/s", "mink frames/s", "retarget / mink", "IK loop / mink"],
        rows,
        "The CMU walk (524 frames), fastest of 3 runs each. Goals: 10× mink, and 10× real time (1,200 frames/s).",
    )


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "speedup_vs_mink", "ik_speedup_vs_mink", "frames_per_s", "ik_frames_per_s")
