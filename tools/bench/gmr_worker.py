"""Time GMR (General Motion Retargeting, MIT, github.com/YanjieZe/GMR) on human frames kinrig prepared.

Run with an interpreter that has GMR's own dependencies (mink, qpsolvers with daqp, scipy, rich), never
kinrig's: ``PYTHON gmr_worker.py --gmr CHECKOUT --robot ROBOT.xml --config CONFIG.json --frames FRAMES.npz``.
FRAMES.npz holds ``names`` (J,), ``positions`` (F, J, 3) in metres, z up, and ``quats`` (F, J, 4; w x y z),
the world frames of the capture's joints named as GMR's config expects. GMR is used as its own
``scripts/bvh_to_robot.py`` uses it: one ``GeneralMotionRetargeting.retarget(frame)`` per frame, warm-started;
only those calls are timed. Prints one JSON object: frames, seconds, frames_per_s, and the robot's qpos
(F, nq) saved beside FRAMES.npz as ``gmr_qpos.npy``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
import types
from pathlib import Path

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gmr", type=Path, required=True, help="a GMR checkout (its general_motion_retargeting/)")
    parser.add_argument("--robot", type=Path, required=True, help="the robot's MJCF")
    parser.add_argument("--robot-key", default="stanford_toddy", help="GMR's name for the robot")
    parser.add_argument("--config", type=Path, required=True, help="GMR's IK config for this robot")
    parser.add_argument("--frames", type=Path, required=True, help="the human frames (see the docstring)")
    args = parser.parse_args()
    # GMR's package __init__ imports its viewer and SMPL-X/torch loaders, which retargeting does not use: make
    # the package without running it, then import the retargeting module (it imports only .params).
    package = types.ModuleType("general_motion_retargeting")
    package.__path__ = [str(args.gmr / "general_motion_retargeting")]
    sys.modules["general_motion_retargeting"] = package
    motion_retarget = importlib.import_module("general_motion_retargeting.motion_retarget")

    motion_retarget.ROBOT_XML_DICT[args.robot_key] = args.robot
    motion_retarget.IK_CONFIG_DICT.setdefault("kinrig", {})[args.robot_key] = args.config
    data = np.load(args.frames)
    names = [str(n) for n in data["names"]]
    positions, quats = data["positions"], data["quats"]
    frames = [{name: (positions[f, j], quats[f, j]) for j, name in enumerate(names)} for f in range(positions.shape[0])]
    gmr = motion_retarget.GeneralMotionRetargeting("kinrig", args.robot_key, actual_human_height=1.75)
    qpos = np.zeros((len(frames), gmr.model.nq))
    start = time.perf_counter()
    for f, frame in enumerate(frames):
        qpos[f] = gmr.retarget(frame)
    seconds = time.perf_counter() - start
    np.save(args.frames.with_name("gmr_qpos.npy"), qpos)
    print(json.dumps({"frames": len(frames), "seconds": seconds, "frames_per_s": len(frames) / seconds}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
