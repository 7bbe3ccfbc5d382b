"""glTF characters: import time of each shared character, and the imported skin's LBS beside MuJoCo's native skin.

    tools/bench.py gltf [--json] [--repeat N] [--frames N] [--rounds R]

For each skinned glTF character in ``../shared/data/characters`` beside the checkout (CesiumMan, RiggedSimple,
the MPFB2 human; those not here are skipped): ``import_ms``, the fastest of ``--repeat`` runs of
``kinrig.io.rigs.load_rig`` (read, checked, the rig built, handles found), and the per-frame skinning of the
imported rig and weights exactly as the ``skin`` section measures a bundle (:func:`bench.skin.measure_rig`:
LBS with normals, float32, beside ``mjv_updateScene``'s skin on a model carrying MuJoCo's ``<skin>`` of the
same mesh and weights, interleaved rounds, the median). ``--json`` prints
``{"CesiumMan": {"import_ms", "lbs_ms", "mujoco_skin_ms"}, …}``. Goal: LBS ≤ 1.0× MuJoCo's skin time.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from bench.characters import ROOT
from bench.figures import Table, cell, ratio
from bench.skin import measure_rig
from bench.timing import repeat
from kinrig.io.rigs import load_rig
from kinrig.skinning import DEFAULT_NORMALS

FOLDER = ROOT.parent / "shared" / "data" / "characters"
CHARACTERS = {
    "CesiumMan": "CesiumMan/CesiumMan.glb",
    "RiggedSimple": "RiggedSimple/RiggedSimple.glb",
    "MPFB2Human": "MPFB2Human/human_game_engine.glb",
}


def measure(path: Path, repeats: int, frames: int, rounds: int) -> dict[str, float]:
    runs = repeat(lambda: load_rig(path), repeats)
    rig = runs.result
    assert rig.weights is not None
    skin = measure_rig(rig, rig.weights, frames, rounds, "float32", DEFAULT_NORMALS)
    return {"import_ms": round(1e3 * runs.best, 3), "lbs_ms": skin["lbs_ms"], "mujoco_skin_ms": skin["mujoco_skin_ms"]}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py gltf", description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON only")
    parser.add_argument("--repeat", type=int, default=5, help="imports per character; the fastest is kept (5)")
    parser.add_argument("--frames", type=int, default=400, help="frames per skinning measurement (default 400)")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds; the median is kept (default 7)")
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.frames < 1 or args.rounds < 1:
        parser.error("--repeat, --frames and --rounds must be at least 1")
    results: dict[str, dict[str, float]] = {}
    for name, relative in CHARACTERS.items():
        path = FOLDER / relative
        if not path.is_file():
            continue
        results[name] = r = measure(path, args.repeat, args.frames, args.rounds)
        if not args.json:
            print(
                f"{name:12s} import {r['import_ms']:.1f} ms   LBS {r['lbs_ms']:.3f} ms "
                f"({r['lbs_ms'] / r['mujoco_skin_ms']:.2f}x MuJoCo's skin {r['mujoco_skin_ms']:.3f} ms)",
                flush=True,
            )
    if args.json:
        print(json.dumps(results))
    elif not results:
        print(f"no glTF characters in {FOLDER}")
    return 0


def table(result: dict[str, Any]) -> Table:
    rows = [
        [name, cell(r["import_ms"], 1), cell(r["lbs_ms"], 3), cell(r["mujoco_skin_ms"], 3)]
        + [ratio(r["lbs_ms"] / r["mujoco_skin_ms"] if r.get("mujoco_skin_ms") else None)]
        for name, r in result.items()
    ]
    return Table(
        ["character", "import ms", "LBS ms", "MuJoCo skin ms", "LBS / MuJoCo"],
        rows,
        "import: the fastest of 5 loads (read, checked, rig built, handles found); skinning: ms per frame, "
        "float32, normals moved with the blend, median of 7 interleaved rounds × 400 frames. Goal: LBS / MuJoCo ≤ 1.",
    )


def headline(result: dict[str, Any]) -> dict[str, float]:
    """LBS over MuJoCo's skin (the goal), then the import and LBS times."""
    shares = {f"{name}.lbs/mujoco": r["lbs_ms"] / r["mujoco_skin_ms"] for name, r in result.items()}
    return (
        shares
        | {f"{name}.import_ms": r["import_ms"] for name, r in result.items()}
        | {f"{name}.lbs_ms": r["lbs_ms"] for name, r in result.items()}
    )
