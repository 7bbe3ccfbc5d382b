"""Skinning frame times: our LBS (with normals) and DQS beside MuJoCo's native skin, in the same run.

    tools/bench.py skin [--json] [--frames N] [--rounds R] [--dtype float32|float64] [--normals mesh|transform]

For the bundled critter and the course's armadillo, hand and dragon (the dragon with automatic weights,
``kinrig.skinning.weights.bone_heat_weights`` computed afresh each run — about 2 s, so no cache to go stale): one model
carrying MuJoCo's ``<skin>`` of the same mesh and weights, 32 seeded random poses (kinematics done beforehand,
not timed), and per round the mean time per frame of

- ``lbs``: ``Skinner.deform(data, "lbs", out=skinner.buffers())`` — positions and unit normals (``--normals``,
  default the skinner's default), into preallocated arrays;
- ``dqs``: ``Skinner.deform(data, "dqs")`` — the same with dual quaternions;
- (printed, not in ``--json``) both again with the other normals mode;
- ``mujoco_skin``: ``mjv_updateScene`` with skin drawing on minus the same with it off (MuJoCo computes skin
  vertices and normals only when drawing skins).

The four are interleaved in every round, and each figure is the median over rounds. ``--json`` prints
``{"critter": {"lbs_ms": x, "dqs_ms": x, "mujoco_skin_ms": x}, "armadillo": {...}, "hand": {...}, "dragon": {...}}``.
Goals (issue 4): LBS ≤ 1.0× MuJoCo's skin time, DQS ≤ 2×, dragon LBS ≤ 1.5 ms per frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from collections.abc import Callable

import mujoco
import numpy as np

from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig, SkinWeights
from kinrig.io.bundle import load_bundle
from kinrig.io.paths import character_bundle
from kinrig.skinning import DEFAULT_NORMALS, NORMALS, Skinner
from kinrig.skinning.native import NativeSkin, native_skin_model

CHARACTERS = ("critter", "armadillo", "hand", "dragon")
POSES = 32
DRAGON_LBS_GOAL_MS = 1.5


def character(name: str) -> tuple[Rig, SkinWeights]:
    """The bundle and its weights (automatic bone-heat weights when it ships none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dragon's missing weights file
        rig = load_bundle(character_bundle(name))
    if rig.weights is not None:
        return rig, rig.weights
    from kinrig.skinning.weights import bone_heat_weights

    return rig, bone_heat_weights(rig)


def poses(model: mujoco.MjModel, count: int, seed: int = 0) -> list[mujoco.MjData]:
    """``count`` data in random poses (rest ± 0.6 rad per hinge), kinematics done."""
    rng = np.random.default_rng(seed)
    result = []
    for _ in range(count):
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
        data.qpos[:] += rng.uniform(-0.6, 0.6, model.nq)
        mujoco.mj_kinematics(model, data)
        result.append(data)
    return result


def per_frame_ms(step: Callable[[mujoco.MjData], object], frames: list[mujoco.MjData], count: int) -> float:
    start = time.perf_counter()
    for i in range(count):
        step(frames[i % len(frames)])
    return (time.perf_counter() - start) / count * 1e3


def measure(name: str, frames: int, rounds: int, dtype: str, normals: str) -> dict[str, float]:
    """Median per-frame milliseconds: lbs, dqs and mujoco_skin (and *_other: the other normals mode)."""
    rig, weights = character(name)
    model = native_skin_model(rig, weights)
    native = NativeSkin(model)
    other = next(mode for mode in NORMALS if mode != normals)
    skinners = {
        mode: Skinner(model, rig.vertices, rig.faces, weights, dtype=np.dtype(dtype), normals=mode)
        for mode in (normals, other)
    }
    data = poses(model, POSES)
    buffers = {mode: skinner.buffers() for mode, skinner in skinners.items()}  # preallocated, fastest layout

    def skin(mode: str, method: str) -> Callable[[mujoco.MjData], object]:
        return lambda d: skinners[mode].deform(d, method, out=buffers[mode])

    steps: dict[str, Callable[[mujoco.MjData], object]] = {
        "lbs": skin(normals, "lbs"),
        "dqs": skin(normals, "dqs"),
        "lbs_other": skin(other, "lbs"),
        "dqs_other": skin(other, "dqs"),
        "skin_on": lambda d: native.update_scene(d, skin=True),
        "skin_off": lambda d: native.update_scene(d, skin=False),
    }
    for step in steps.values():  # warm up caches and lazy allocations
        per_frame_ms(step, data, max(frames // 10, 5))
    samples: dict[str, list[float]] = {key: [] for key in ("lbs", "dqs", "mujoco_skin", "lbs_other", "dqs_other")}
    for _ in range(rounds):
        times = {key: per_frame_ms(step, data, frames) for key, step in steps.items()}
        for key in ("lbs", "dqs", "lbs_other", "dqs_other"):
            samples[key].append(times[key])
        samples["mujoco_skin"].append(times["skin_on"] - times["skin_off"])
    return {f"{key}_ms": round(statistics.median(values), 4) for key, values in samples.items()}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py skin", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON only")
    parser.add_argument("--frames", type=int, default=400, help="frames per measurement (default 400)")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds; the median is kept (default 7)")
    parser.add_argument(
        "--dtype", choices=("float32", "float64"), default="float32", help="skinning precision (default float32)"
    )
    parser.add_argument(
        "--normals", choices=NORMALS, default=DEFAULT_NORMALS, help=f"normals mode (default {DEFAULT_NORMALS})"
    )
    parser.add_argument("--only", choices=CHARACTERS, action="append", help="measure only these characters")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.rounds < 1:
        parser.error("--frames and --rounds must be at least 1")
    results = {}
    for name in args.only or CHARACTERS:
        results[name] = measure(name, args.frames, args.rounds, args.dtype, args.normals)
        if not args.json:
            r = results[name]
            mj = r["mujoco_skin_ms"]
            print(
                f"{name:10s} LBS {r['lbs_ms']:.3f} ms ({r['lbs_ms'] / mj:.2f}x MuJoCo)  "
                f"DQS {r['dqs_ms']:.3f} ms ({r['dqs_ms'] / mj:.2f}x)  MuJoCo skin {mj:.3f} ms   "
                f"[other normals: LBS {r['lbs_other_ms']:.3f} ms ({r['lbs_other_ms'] / mj:.2f}x), "
                f"DQS {r['dqs_other_ms']:.3f} ms ({r['dqs_other_ms'] / mj:.2f}x)]",
                flush=True,
            )
    if args.json:
        keys = ("lbs_ms", "dqs_ms", "mujoco_skin_ms")
        print(json.dumps({name: {key: r[key] for key in keys} for name, r in results.items()}))
        return 0
    print(f"\n{args.dtype}, normals={args.normals}, median of {args.rounds} rounds x {args.frames} frames")
    print("goals: LBS <= 1.0x MuJoCo, DQS <= 2.0x MuJoCo, dragon LBS <= 1.5 ms")
    for name, r in results.items():
        checks = [f"LBS {'met' if r['lbs_ms'] <= r['mujoco_skin_ms'] else 'missed'}"]
        checks.append(f"DQS {'met' if r['dqs_ms'] <= 2 * r['mujoco_skin_ms'] else 'missed'}")
        if name == "dragon":
            checks.append(f"dragon LBS {'met' if r['lbs_ms'] <= DRAGON_LBS_GOAL_MS else 'missed'}")
        print(f"  {name}: {', '.join(checks)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
