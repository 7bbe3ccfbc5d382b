"""Skinning: kinrig's LBS and DQS (with normals) beside MuJoCo's native skin, ms per frame in the same run.

    tools/bench.py skin [--json] [--frames N] [--rounds R] [--dtype float32|float64] [--normals mesh|transform]

For the bundled critter and the course's armadillo, hand and dragon (the dragon with automatic weights,
``kinrig.skinning.weights.bone_heat_weights`` computed afresh each run, so no cache can go stale): one model
carrying MuJoCo's ``<skin>`` of the same mesh and weights, 32 seeded random poses (rest ± 0.6 rad per hinge,
kinematics done beforehand, not timed), and per round the mean time per frame of

- ``lbs``: ``Skinner.deform(data, "lbs", out=skinner.buffers())``: positions and unit normals (``--normals``,
  default the skinner's default), into preallocated arrays;
- ``dqs``: ``Skinner.deform(data, "dqs")``: the same with dual quaternions;
- (printed, not in ``--json``) both again with the other normals mode;
- ``mujoco_skin``: ``mjv_updateScene`` with skin drawing on minus the same with it off (MuJoCo computes skin
  vertices and normals only when drawing skins).

The four are interleaved in every round, and each figure is the median over rounds. ``--json`` prints
``{"critter": {"lbs_ms", "dqs_ms", "mujoco_skin_ms"}, "armadillo": {…}, "hand": {…}, "dragon": {…}}``.
Goals: LBS ≤ 1.0× MuJoCo's skin time, DQS ≤ 2×, dragon LBS ≤ 1.5 ms per frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from bench import characters
from bench.figures import Table, cell, ratio
from bench.timing import mean_per_call
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig, SkinWeights
from kinrig.skinning import DEFAULT_NORMALS, NORMALS, Skinner
from kinrig.skinning.native import NativeSkin, native_skin_model

CHARACTERS = ("critter", "armadillo", "hand", "dragon")
POSES = 32
SPREAD = 0.6  # radians either side of rest, per hinge
DRAGON_LBS_GOAL_MS = 1.5

Step = Callable[[mujoco.MjData], object]


def rig_and_weights(name: str) -> tuple[Rig, SkinWeights]:
    """The bundle and its weights (automatic bone-heat weights when it ships none)."""
    rig = characters.rig(name)
    if rig.weights is not None:
        return rig, rig.weights
    from kinrig.skinning.weights import bone_heat_weights

    return rig, bone_heat_weights(rig)


def posed(model: mujoco.MjModel) -> list[mujoco.MjData]:
    """POSES data in seeded random poses, kinematics done."""
    out = []
    for qpos in characters.seeded_qpos(model, POSES, SPREAD, seed=0):
        data = mujoco.MjData(model)
        reset_to_rest(model, data)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        out.append(data)
    return out


def measure(name: str, frames: int, rounds: int, dtype: str, normals: str) -> dict[str, float]:
    """Median per-frame milliseconds: lbs, dqs and mujoco_skin (and *_other: the other normals mode)."""
    return measure_rig(*rig_and_weights(name), frames, rounds, dtype, normals)


def measure_rig(rig: Rig, weights: SkinWeights, frames: int, rounds: int, dtype: str, normals: str) -> dict[str, float]:
    """:func:`measure` of a rig and its weights (any rig: the ``gltf`` section's imported ones too)."""
    model = native_skin_model(rig, weights)
    native = NativeSkin(model)
    other = next(mode for mode in NORMALS if mode != normals)
    skinners = {
        mode: Skinner(model, rig.vertices, rig.faces, weights, dtype=np.dtype(dtype), normals=mode)
        for mode in (normals, other)
    }
    data = posed(model)
    buffers = {mode: skinner.buffers() for mode, skinner in skinners.items()}  # preallocated, fastest layout

    def skin(mode: str, method: str) -> Step:
        return lambda d: skinners[mode].deform(d, method, out=buffers[mode])

    steps: dict[str, Step] = {
        "lbs": skin(normals, "lbs"),
        "dqs": skin(normals, "dqs"),
        "lbs_other": skin(other, "lbs"),
        "dqs_other": skin(other, "dqs"),
        "skin_on": lambda d: native.update_scene(d, skin=True),
        "skin_off": lambda d: native.update_scene(d, skin=False),
    }
    for step in steps.values():  # warm up caches and lazy allocations
        mean_per_call(step, data, max(frames // 10, 5))
    samples: dict[str, list[float]] = {key: [] for key in ("lbs", "dqs", "mujoco_skin", "lbs_other", "dqs_other")}
    for _ in range(rounds):
        ms = {key: 1e3 * mean_per_call(step, data, frames) for key, step in steps.items()}
        for key in ("lbs", "dqs", "lbs_other", "dqs_other"):
            samples[key].append(ms[key])
        samples["mujoco_skin"].append(ms["skin_on"] - ms["skin_off"])
    return {f"{key}_ms": round(statistics.median(values), 4) for key, values in samples.items()}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py skin", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON only")
    parser.add_argument("--frames", type=int, default=400, help="frames per measurement (default 400)")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds; the median is kept (default 7)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32", help="precision (float32)")
    parser.add_argument("--normals", choices=NORMALS, default=DEFAULT_NORMALS, help=f"(default {DEFAULT_NORMALS})")
    parser.add_argument("--only", choices=CHARACTERS, action="append", help="measure only these characters")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.rounds < 1:
        parser.error("--frames and --rounds must be at least 1")
    results = {}
    for name in args.only or CHARACTERS:
        results[name] = r = measure(name, args.frames, args.rounds, args.dtype, args.normals)
        if not args.json:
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
    print(f"goals: LBS <= 1.0x MuJoCo, DQS <= 2.0x MuJoCo, dragon LBS <= {DRAGON_LBS_GOAL_MS} ms")
    for name, r in results.items():
        checks = [f"LBS {'met' if r['lbs_ms'] <= r['mujoco_skin_ms'] else 'missed'}"]
        checks.append(f"DQS {'met' if r['dqs_ms'] <= 2 * r['mujoco_skin_ms'] else 'missed'}")
        if name == "dragon":
            checks.append(f"dragon LBS {'met' if r['lbs_ms'] <= DRAGON_LBS_GOAL_MS else 'missed'}")
        print(f"  {name}: {', '.join(checks)}")
    return 0


def ratios(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per character: LBS and DQS over MuJoCo's skin time, from the same run."""
    return {
        name: {k: r[f"{k}_ms"] / r["mujoco_skin_ms"] for k in ("lbs", "dqs")}
        for name, r in result.items()
        if r.get("mujoco_skin_ms")
    }


def table(result: dict[str, Any]) -> Table:
    shares = ratios(result)
    rows = [
        [name, cell(r["lbs_ms"], 3), cell(r["dqs_ms"], 3), cell(r["mujoco_skin_ms"], 3)]
        + [ratio(shares.get(name, {}).get(k)) for k in ("lbs", "dqs")]
        for name, r in result.items()
    ]
    return Table(
        ["character", "LBS ms", "DQS ms", "MuJoCo skin ms", "LBS / MuJoCo", "DQS / MuJoCo"],
        rows,
        "ms per frame, float32, normals moved with the blend; median of 7 interleaved rounds × 400 frames. "
        f"Goals: LBS / MuJoCo ≤ 1, DQS / MuJoCo ≤ 2, dragon LBS ≤ {DRAGON_LBS_GOAL_MS} ms.",
    )


def headline(result: dict[str, Any]) -> dict[str, float]:
    """LBS and DQS over MuJoCo's skin (the goals), and LBS's own time."""
    shares = {f"{name}.{k}/mujoco": v for name, r in ratios(result).items() for k, v in r.items()}
    return shares | {f"{name}.lbs_ms": r["lbs_ms"] for name, r in result.items()}
