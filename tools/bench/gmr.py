"""GMR: the CMU walk onto ToddlerBot by GMR (General Motion Retargeting) and by kinrig, in the same run.

GMR (MIT, github.com/YanjieZe/GMR; not a dependency of kinrig, never imported by it) retargets with mink and a
hand-written IK config per robot and source; its repository ships one for ToddlerBot from BVH
(``bvh_to_toddy.json``, written for the LAFAN1 skeleton). It runs in its own interpreter (``--gmr-python``,
with GMR's requirements: mink, qpsolvers with daqp, scipy, rich) from a checkout (``--gmr``), on the shared
``toddlerbot/toddy_mocap.xml`` (the file GMR ships). The capture goes to it as GMR's BVH loader makes it: world
positions (metres, z up) and orientations of the joints, the CMU names mapped to LAFAN1's (Spine1 → Spine2,
the foot's position with the toe's orientation as ``*FootMod``), scaled to a 1.75 m person (the hips at rest
:data:`HIP_RATIO` of the height above the lowest point; a capture's head joint is no measure of its top). Only GMR's
``retarget(frame)`` calls are timed (:mod:`bench.gmr_worker`), once (GMR takes seconds).

kinrig: :func:`kinrig.retarget.retarget` of the same walk onto the same file, no configuration, fastest of
``--repeat`` runs (the whole retarget, BVH kinematics included).

``--json`` prints ``{"toddlerbot": {"frames_per_s", "gmr_frames_per_s", "speedup_vs_gmr"}}`` (``{}`` when no
GMR checkout is given: ``--gmr`` or ``$GMR_CHECKOUT``, its interpreter ``--gmr-python`` or ``$GMR_PYTHON``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from bench.figures import Table, cell, pick, ratio
from bench.retarget import MOTION, WALK
from bench.timing import repeat
from kinrig.core.rotations import matrix_to_quat, quat_multiply
from kinrig.io.bvh import Motion, read_bvh

ROBOTS = MOTION.parent / "robots"
TODDLERBOT = ROBOTS / "toddlerbot" / "toddy_mocap.xml"
#: GMR's LAFAN1 joint names → the CMU walk's
LAFAN_FROM_CMU = {
    "Hips": "Hips",
    "Spine2": "Spine1",
    "LeftUpLeg": "LeftUpLeg",
    "LeftLeg": "LeftLeg",
    "LeftArm": "LeftArm",
    "LeftForeArm": "LeftForeArm",
    "LeftHand": "LeftHand",
    "RightUpLeg": "RightUpLeg",
    "RightLeg": "RightLeg",
    "RightArm": "RightArm",
    "RightForeArm": "RightForeArm",
    "RightHand": "RightHand",
}
#: y up → z up, as GMR's BVH loader turns LAFAN1
Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
HEIGHT_M = 1.75
#: hip joint height / stature of an adult (anthropometric tables: about a half)
HIP_RATIO = 0.5


def gmr_frames(motion: Motion, out: Path) -> None:
    """Write GMR's human frames of ``motion`` (see the module docstring) to ``out`` (.npz)."""
    positions, quats, _ = motion.kinematics()
    rest = motion.rest() @ Y_TO_Z.T
    height = (rest[motion.index("Hips"), 2] - rest[:, 2].min()) / HIP_RATIO  # the person's height, from the hips
    turn = matrix_to_quat(Y_TO_Z)
    names, pos, rot = [], [], []
    for lafan, cmu in LAFAN_FROM_CMU.items():
        j = motion.index(cmu)
        names.append(lafan)
        pos.append(positions[:, j])
        rot.append(quats[:, j])
    for side in ("Left", "Right"):
        names.append(f"{side}FootMod")
        pos.append(positions[:, motion.index(f"{side}Foot")])
        rot.append(quats[:, motion.index(f"{side}ToeBase")])
    world = np.stack(pos, axis=1) @ Y_TO_Z.T * (HEIGHT_M / height)
    turned = quat_multiply(np.broadcast_to(turn, np.stack(rot, axis=1).shape), np.stack(rot, axis=1))
    np.savez(out, names=np.array(names), positions=world, quats=turned)


def run_gmr(args: argparse.Namespace, motion: Motion) -> dict[str, Any]:
    """GMR's worker in its own interpreter: its JSON (frames, seconds, frames_per_s)."""
    config = args.gmr / "general_motion_retargeting" / "ik_configs" / "bvh_to_toddy.json"
    with tempfile.TemporaryDirectory() as folder:
        frames = Path(folder) / "frames.npz"
        gmr_frames(motion, frames)
        worker = Path(__file__).with_name("gmr_worker.py")
        command = [str(args.gmr_python), str(worker), "--gmr", str(args.gmr), "--robot", str(args.robot)]
        command += ["--config", str(config), "--frames", str(frames)]
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "KINRIG_BENCH_TREE")}
        done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
        if done.returncode != 0:
            raise SystemExit(f"tools/bench.py gmr: GMR failed:\n{done.stderr.strip()}")
        return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def run_kinrig(args: argparse.Namespace, motion: Motion) -> float:
    """kinrig's frames per second retargeting ``motion`` onto ``args.robot`` (loaded once, as ``kinrig
    retarget`` loads it; the loading is not timed), the fastest of ``--repeat`` runs."""
    from kinrig.io.robot_rig import load_robot_rig
    from kinrig.retarget.robot import retarget_robot

    rig = load_robot_rig(args.robot, shapes=False)
    runs = repeat(lambda: retarget_robot(rig, motion), args.repeat)
    return float(runs.result.quality.frames / runs.best)


def table(result: dict[str, Any]) -> Table:
    rows = [
        [
            name,
            cell(entry.get("frames_per_s"), 0),
            cell(entry.get("gmr_frames_per_s"), 1),
            ratio(entry.get("speedup_vs_gmr")),
        ]
        for name, entry in result.items()
    ]
    return Table(["robot", "kinrig frames/s", "GMR frames/s", "kinrig / GMR"], rows)


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "speedup_vs_gmr", "frames_per_s")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py gmr", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the summary object")
    parser.add_argument(
        "--gmr",
        type=Path,
        default=os.environ.get("GMR_CHECKOUT"),
        help="a checkout of github.com/YanjieZe/GMR (default $GMR_CHECKOUT; without one the section is skipped)",
    )
    parser.add_argument(
        "--gmr-python",
        type=Path,
        default=Path(os.environ.get("GMR_PYTHON", sys.executable)),
        help="an interpreter with GMR's requirements (default $GMR_PYTHON, else this one)",
    )
    parser.add_argument("--robot", type=Path, default=TODDLERBOT, help="the ToddlerBot MJCF GMR's config is for")
    parser.add_argument("--bvh", type=Path, default=WALK)
    parser.add_argument("--repeat", type=int, default=3, help="kinrig runs; the fastest is kept")
    parser.add_argument("--no-kinrig", action="store_true", help="time GMR alone")
    args = parser.parse_args(argv)
    if args.gmr is None or not (args.gmr / "general_motion_retargeting").is_dir() or not args.robot.is_file():
        print("tools/bench.py gmr: skipped (give --gmr CHECKOUT and the shared toddlerbot)", file=sys.stderr)
        print(json.dumps({}) if args.json else "skipped")
        return 0
    motion = read_bvh(args.bvh)
    gmr = run_gmr(args, motion)
    entry: dict[str, Any] = {"gmr_frames_per_s": round(gmr["frames_per_s"], 1)}
    if not args.no_kinrig:
        rate = run_kinrig(args, motion)
        entry["frames_per_s"] = round(rate, 1)
        entry["speedup_vs_gmr"] = round(rate / gmr["frames_per_s"], 1)
    result = {"toddlerbot": entry}
    print(json.dumps(result) if args.json else table(result).markdown())
    return 0
