"""Automatic weights: bone-heat weights on the critter and the course's characters, and their stages.

    tools/bench.py weights [--json] [--repeat N]


Per character: the whole ``bone_heat_weights`` call (median of N runs) and its stages (cotangent Laplacian,
point-to-bone distances, visibility rays, assembling the system, sparse LU
factorisation, the per-joint solves), the same call without
the visibility test, and for the characters that ship weights the share of vertices whose dominant joint
matches them. There is no peer implementation installed to run beside it.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from bench import characters
from bench.figures import Table, cell, pick
from bench.timing import repeat as run_repeatedly
from kinrig.skinning.weights import Bones, bone_heat_weights, cotangent_laplacian
from kinrig.skinning.weights.heat import factorise, heat_system, nearest_bones

CHARACTERS = ("critter", "armadillo", "hand", "dragon")
T = TypeVar("T")


def timed(call: Callable[[], T], repeat: int) -> tuple[float, T]:
    """(median seconds of ``repeat`` runs, the last run's result)."""
    runs = run_repeatedly(call, repeat)
    return runs.median, runs.result


def measure(name: str, repeat: int) -> dict[str, float]:
    rig = characters.rig(name)
    bones = Bones.of_rig(rig)
    figures: dict[str, float] = {"vertices": rig.vertices.shape[0], "joints": rig.num_joints}
    figures["total_s"], weights = timed(lambda: bone_heat_weights(rig), repeat)
    figures["no_visibility_s"], _ = timed(lambda: bone_heat_weights(rig, visibility=False), repeat)
    figures["laplacian_s"], (laplacian, mass) = timed(lambda: cotangent_laplacian(rig.vertices, rig.faces), 1)
    figures["distances_s"], _ = timed(lambda: bones.distances(rig.vertices), 1)
    with_rays, (nearest, attach, _) = timed(lambda: nearest_bones(rig, bones, laplacian, True), 1)
    without_rays, _ = timed(lambda: nearest_bones(rig, bones, laplacian, False), 1)
    figures["visibility_s"] = with_rays - without_rays
    figures["system_s"], (system, rhs) = timed(lambda: heat_system(rig, bones, laplacian, mass, nearest, attach), 1)
    figures["factorise_s"], lu = timed(lambda: factorise(system), 1)
    drivers = np.unique(bones.owner)
    figures["solves_s"], _ = timed(lambda: [lu.solve(rhs[:, j].toarray().ravel()) for j in drivers], 1)
    figures["unattached_share"] = float(np.mean(~attach.any(axis=1)))
    if rig.weights is not None:
        figures["dominant_match"] = float(np.mean(weights.dominant_joint() == rig.weights.dominant_joint()))
    return figures


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py weights", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeat", type=int, default=3, help="runs per timing (median; default 3)")
    args = parser.parse_args(argv)
    results = {name: measure(name, args.repeat) for name in CHARACTERS}
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    for name, f in results.items():
        match = f" dominant match {f['dominant_match']:.1%}" if "dominant_match" in f else ""
        print(
            f"{name:9s} {int(f['vertices']):6d} vertices: {f['total_s']:6.2f} s "
            f"(no visibility {f['no_visibility_s']:.2f} s; laplacian {f['laplacian_s']:.2f}, distances "
            f"{f['distances_s']:.2f}, rays {f['visibility_s']:.2f}, system {f['system_s']:.2f}, "
            f"factorise {f['factorise_s']:.2f}, solves {f['solves_s']:.2f}); "
            f"unattached {f['unattached_share']:.1%}{match}"
        )
    return 0


STAGES = ("laplacian_s", "distances_s", "visibility_s", "system_s", "factorise_s", "solves_s")


def table(result: dict[str, Any]) -> Table:
    rows = [
        [name, f"{int(f['vertices']):,}", cell(f["total_s"], 2), cell(f["no_visibility_s"], 2)]
        + [cell(f[stage], 2) for stage in STAGES]
        + [cell(100 * f["dominant_match"], 1) if "dominant_match" in f else "–"]
        for name, f in result.items()
    ]
    return Table(
        ["character", "vertices", "total s", "without visibility s", "Laplacian", "distances", "visibility rays",
         "system", "LU", "solves", "dominant joint = shipped, %"],
        rows,
        "Median of 3 runs (the stages: one run each). No peer implementation is installed to run beside it: "
        "compare a change with `tools/bench.py compare weights`.",
    )  # fmt: skip


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "total_s", "no_visibility_s", "dominant_match")
