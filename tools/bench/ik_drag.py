"""IK drags with the viewer's settings: how much of the body a drag moves (``collateral``), and what it costs.

Per character (critter, armadillo, hand) and handle: every handle's target at rest (held) but this one's,
moved by :data:`DRAG` × size; one solve from rest with the viewer's settings (sub-steps, posture pull, its
tolerance and iteration cap). ``collateral`` is the share of Σ|Δθ| outside the dragged limb (the handle's
joint and its ancestors below the first one shared with another handle), with the default stiffness and,
``collateral_stiffness_1``, with K = 1; ``collateral_own_limb_reachable``: the handles whose limb alone (the
rest pinned) reaches the target. ``collateral_timing``: the same drags timed as the IK cases are, with the
default stiffness, with K = 1, and mink on the same targets (the viewer solver's tolerance, and as many steps
as kinrig may take: its cap per sub-step × the drag's sub-steps); ``stiffness_cost`` = default / K = 1 ms per
solve, ``speedup_vs_mink`` = mink / default.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from bench import characters
from bench.ik_timing import from_rest, mink_from_rest, timed
from bench.peers import MinkPeer
from kinrig.core.pose import reset_to_rest, rest_qpos
from kinrig.ik import IKSolver
from kinrig.ik.stiffness import limb
from kinrig.ik.substeps import piece_count
from kinrig.scene.character import Character
from kinrig.scene.session import MAX_SUBSTEP, POSTURE

CHARACTERS = ("critter", "armadillo", "hand")
DRAG = np.array([0.05, 0.0, 0.08])  # × the character's size, in the viewer's (upright, z-up) frame


def drag_targets(character: Character) -> list[np.ndarray]:
    """Per handle k: every handle's target at rest (held), handle k's moved by DRAG × size."""
    data = mujoco.MjData(character.model)
    reset_to_rest(character.model, data)
    out = []
    for k in range(len(character.rig.handles)):
        targets = data.mocap_pos[character.index.mocap].copy()
        targets[k] += DRAG * character.rig.size()
        out.append(targets)
    return out


def viewer_solver(character: Character, **options: Any) -> IKSolver:
    """An IKSolver with the viewer's settings (sub-steps, posture pull, default tolerance and iteration cap)."""
    return IKSolver(character.model, max_substep=MAX_SUBSTEP * character.rig.size(), posture_weight=POSTURE, **options)


def collateral(character: Character) -> dict[str, dict[str, Any]]:
    """Per handle: the share outside its limb with the default stiffness and with K = 1, and own_limb."""
    rig, model, index = character.rig, character.model, character.index
    rest = rest_qpos(model)
    rows: dict[str, dict[str, Any]] = {}
    for handle, targets in zip(rig.handles, drag_targets(character), strict=True):
        chain = limb(rig.parents, rig.handles, handle)
        outside = set(range(rig.num_joints)) - set(chain)
        row: dict[str, Any] = {}
        for label, options in (("default", {}), ("stiffness_1", {"stiffness": 1.0}), ("own_limb", {"pinned": outside})):
            data = mujoco.MjData(model)
            reset_to_rest(model, data)
            result = viewer_solver(character, **options).solve(data, targets)
            moved = np.abs(data.qpos - rest)[index.qpos].sum(axis=1)
            share = float(1.0 - moved[chain].sum() / moved.sum()) if moved.sum() > 0 else 0.0
            if label == "own_limb":
                row[label] = bool(result.converged)
            else:
                row[label], row[f"{label}_converged"] = round(share, 4), bool(result.converged)
        rows[str(handle)] = row
    return rows


def drag_cost(character: Character, repeat: int) -> dict[str, Any]:
    """The drags timed: default stiffness, K = 1, mink (None without it), and the two ratios."""
    targets = drag_targets(character)
    keys = ("converged", "median_iters", "max_iters", "ms_per_solve")
    default, stiff_1 = viewer_solver(character), viewer_solver(character, stiffness=1.0)
    timing = {
        label: timed(from_rest(s), targets, repeat) for label, s in (("default", default), ("stiffness_1", stiff_1))
    }
    try:
        sites = character.index.site[character.rig.handles]
        assert default.max_substep is not None
        pieces = piece_count(np.zeros((1, 3)), DRAG[None] * character.rig.size(), default.max_substep)
        peer_solve = mink_from_rest(
            MinkPeer(character.model, sites), rest_qpos(character.model), default.tol, default.max_iters * pieces
        )
        peer = timed(peer_solve, targets, repeat)
    except ImportError:
        peer = None
    ms = timing["default"]["ms_per_solve"]
    return {
        "handles": len(targets),
        **{label: {k: row[k] for k in keys} for label, row in timing.items()},
        "mink": {k: peer[k] for k in keys} if peer else None,
        "stiffness_cost": ms / timing["stiffness_1"]["ms_per_solve"],
        "speedup_vs_mink": peer["ms_per_solve"] / ms if peer else None,
    }


def measure(repeat: int, quiet: bool) -> dict[str, Any]:
    """The drag figures of the IK benchmark's ``--json`` (printed as tables unless ``quiet``)."""
    staged = {name: characters.character(name) for name in CHARACTERS}
    shares = {name: collateral(character) for name, character in staged.items()}
    costs = {name: drag_cost(character, repeat) for name, character in staged.items()}
    if not quiet:
        print_tables(shares, costs, repeat)
    return {
        "collateral": {n: {h: row["default"] for h, row in rows.items()} for n, rows in shares.items()},
        "collateral_stiffness_1": {n: {h: row["stiffness_1"] for h, row in rows.items()} for n, rows in shares.items()},
        "collateral_own_limb_reachable": {
            n: [h for h, r in rows.items() if r["own_limb"]] for n, rows in shares.items()
        },
        "collateral_timing": costs,
    }


def print_tables(shares: dict[str, dict[str, dict[str, Any]]], costs: dict[str, dict[str, Any]], repeat: int) -> None:
    print(
        "\ncollateral share (joint motion outside the dragged limb), drag "
        f"({', '.join(f'{v:g}' for v in DRAG)}) × size, the viewer's settings; * = the limb alone can reach it"
    )
    for name, rows in shares.items():
        cells = "  ".join(
            f"{h}{'*' if row['own_limb'] else ''} {row['default']:.3f} ({row['stiffness_1']:.3f})"
            for h, row in rows.items()
        )
        print(f"  {name:<10} default stiffness (stiffness 1): {cells}")
    print(
        f"\nthe same drags timed, fastest of {repeat} each: ms per solve, median over the handles "
        "(median iterations, converged)"
    )
    print(f"  {'':<10}{'default':>20}{'stiffness 1':>20}{'mink':>20}{'default/K=1':>13}{'mink/default':>13}")
    for name, cost in costs.items():
        cells = "".join(
            f"{row['ms_per_solve']:>8.3f} ({row['median_iters']:>4g}, {row['converged']}/{cost['handles']})"
            if row
            else f"{'(not installed)':>20}"
            for row in (cost["default"], cost["stiffness_1"], cost["mink"])
        )
        speedup = f"{cost['speedup_vs_mink']:.1f}x" if cost["speedup_vs_mink"] else "-"
        print(f"  {name:<10}{cells}{cost['stiffness_cost']:>12.2f}x{speedup:>13}")
